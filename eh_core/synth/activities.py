"""Per-scene activity plans: where each person goes, which way they face, what they do.

Each planner returns one ``motion.Plan`` per person for frame times ``t = i / fps``. Ground
paths are integrated at 4 sub-steps per frame with bounded acceleration, so speed changes and
sharp turns obey plausible limits (sprint acceleration ~ 6-8 m/s^2). Everything is drawn from the
``numpy.random.Generator`` passed in, so a plan is a pure function of (seed, arguments).
"""

from __future__ import annotations

import numpy as np

from eh_core.synth.motion import Plan, min_jerk, wrap_angle, zero_dofs

SUBSTEPS = 4
BODY_MARGIN_M = 0.7  # the pelvis keeps this far from the area's edge, so arms and feet stay inside


def _heading_follow(vel: np.ndarray, heading0: float, dt: float, max_rate: float,
                    min_speed: float = 0.5, face: np.ndarray | None = None) -> np.ndarray:
    """(N,) heading that turns towards the velocity (or ``face`` when slow), rate-limited."""
    out = np.empty(len(vel))
    h = heading0
    for i, v in enumerate(vel):  # a rate-limited turn is a recurrence over time
        speed = np.hypot(v[0], v[1])
        if speed > min_speed:
            goal = np.arctan2(v[1], v[0])
        elif face is not None and np.all(np.isfinite(face[i])):
            goal = np.arctan2(face[i, 1], face[i, 0])
        else:
            goal = h
        h = h + np.clip(wrap_angle(goal - h), -max_rate * dt, max_rate * dt)
        out[i] = h
    return out


def _separate(pos: np.ndarray, min_dist: float) -> np.ndarray:
    """Pushes people (P, 2) apart in place so no two pelvises are closer than min_dist."""
    for _ in range(3):
        for a in range(len(pos)):
            for b in range(a + 1, len(pos)):
                d = pos[b] - pos[a]
                n = np.hypot(*d)
                if n < min_dist:
                    push = (min_dist - n) / 2.0 * (d / max(n, 1e-6))
                    pos[a] -= push
                    pos[b] += push
    return pos


def _wall_push(p: np.ndarray, half: float, soft: float = 1.2) -> np.ndarray:
    """Inward push (2,) growing as the pelvis nears the soft boundary at half - soft."""
    push = np.zeros(2)
    for k in range(2):
        over = abs(p[k]) - (half - soft)
        if over > 0:
            push[k] = -np.sign(p[k]) * (over / soft) ** 2 * 6.0
    return push


def _spread_positions(rng: np.random.Generator, n: int, half: float, min_dist: float) -> np.ndarray:
    pts: list[np.ndarray] = []
    while len(pts) < n:
        p = rng.uniform(-half, half, size=2)
        if all(np.hypot(*(p - q)) >= min_dist for q in pts) or rng.random() < 0.01:
            pts.append(p)
    return np.array(pts)


def _steer(vel: np.ndarray, desired: np.ndarray, a_max: float, dt: float) -> np.ndarray:
    dv = desired - vel
    n = np.hypot(*dv)
    return vel + (dv if n <= a_max * dt else dv / n * a_max * dt)


# ----------------------------------------------------------------------------------- tagging
def _jog(rng: np.random.Generator, wander: np.ndarray, pos: np.ndarray, p: int, half: float) -> np.ndarray:
    """Desired velocity (2,) of a runner far from the chaser: jog at 1.6 m/s to a wander point."""
    if np.hypot(*(wander[p] - pos[p])) < 0.5:
        wander[p] = rng.uniform(-half, half, 2)
    to = wander[p] - pos[p]
    return to / max(np.hypot(*to), 1e-6) * 1.6


def plan_tagging(rng: np.random.Generator, num_people: int, num_frames: int, fps: float,
                 area: float) -> list[Plan]:
    """Tag: one chaser sprints at the nearest runner; runners flee and dodge with sharp cuts.

    Catching (pelvises within 0.8 m) swaps the roles; the new chaser pauses 0.6 s first. Top
    speeds 3.4-4.2 m/s, accelerations up to 7 m/s^2.
    """
    dt = 1.0 / (fps * SUBSTEPS)
    steps = num_frames * SUBSTEPS
    half = area / 2.0 - BODY_MARGIN_M
    pos = _spread_positions(rng, num_people, half * 0.8, 1.6)
    vel = np.zeros((num_people, 2))
    v_top = rng.uniform(3.4, 4.2, num_people)
    chaser = int(rng.integers(num_people))
    pause = 0.0
    dodge_dir = rng.choice([-1.0, 1.0], num_people)
    dodge_timer = rng.uniform(0.3, 1.0, num_people)
    wander = _spread_positions(rng, num_people, half, 0.5)
    traj = np.zeros((steps, num_people, 2))
    vels = np.zeros((steps, num_people, 2))
    chasers = np.zeros(steps, dtype=int)
    for s in range(steps):
        for p in range(num_people):
            if p == chaser and num_people > 1:
                others = [q for q in range(num_people) if q != p]
                q = min(others, key=lambda q: np.hypot(*(pos[q] - pos[p])))
                lead = pos[q] + 0.3 * vel[q] - pos[p]
                desired = lead / max(np.hypot(*lead), 1e-6) * v_top[p] * (0.0 if pause > 0 else 1.0)
            elif num_people > 1:
                away = pos[p] - pos[chaser]
                dist = np.hypot(*away)
                dodge_timer[p] -= dt
                if dodge_timer[p] <= 0:
                    dodge_dir[p] = -dodge_dir[p] if rng.random() < 0.75 else dodge_dir[p]
                    dodge_timer[p] = rng.uniform(0.35, 0.9)
                if dist < 4.0:
                    flee = away / max(dist, 1e-6)
                    ang = dodge_dir[p] * rng.uniform(0.5, 1.1) if dist < 2.5 else 0.3 * dodge_dir[p]
                    c, s_ = np.cos(ang), np.sin(ang)
                    desired = np.array([c * flee[0] - s_ * flee[1], s_ * flee[0] + c * flee[1]])
                    desired *= v_top[p] * (0.95 if dist < 2.5 else 0.7)
                else:
                    desired = _jog(rng, wander, pos, p, half)
            else:  # alone: jog about
                desired = _jog(rng, wander, pos, p, half)
            desired = desired + _wall_push(pos[p], half) * 1.5
            vel[p] = _steer(vel[p], desired, 7.0, dt)
            sp = np.hypot(*vel[p])
            if sp > v_top[p]:
                vel[p] *= v_top[p] / sp
        pos = pos + vel * dt
        pos = np.clip(_separate(pos, 0.7), -half, half)
        pause = max(0.0, pause - dt)
        if pause <= 0:
            for q in range(num_people):
                if q != chaser and np.hypot(*(pos[q] - pos[chaser])) < 0.8:
                    chaser, pause = q, 0.6
                    break
        traj[s], vels[s], chasers[s] = pos, vel, chaser
    frames = slice(SUBSTEPS - 1, steps, SUBSTEPS)
    plans = []
    for p in range(num_people):
        path = traj[frames, p]
        chaser_pos = traj[frames][np.arange(num_frames), chasers[frames]]
        to_chaser = chaser_pos - path
        heading = _heading_follow(vels[frames, p], float(rng.uniform(-np.pi, np.pi)), 1.0 / fps,
                                  np.radians(330.0), face=to_chaser)
        is_chaser = chasers[frames] == p
        # Runners glance at the chaser; the chaser watches the nearest runner (= its target).
        targets = np.where(is_chaser[:, None], path + np.stack([np.cos(heading), np.sin(heading)], 1) * 3,
                           chaser_pos)
        gaze = np.concatenate([targets, np.full((num_frames, 1), 1.2)], axis=1)
        plans.append(Plan(pos=path, heading=heading, lift=np.zeros(num_frames), gaze=gaze,
                          look_around=1.0))
    return plans


# ----------------------------------------------------------------------------------- fencing
def _fencing_stance(num_frames: int) -> dict[str, np.ndarray]:
    """En garde: side-on, knees bent, sword (right) arm forward, back arm raised behind."""
    ones = np.ones(num_frames)
    return {
        "root_yaw": -30.0 * ones, "spine_yaw": 12.0 * ones, "spine_pitch": 6.0 * ones,
        "hip_flex_R": 30.0 * ones, "hip_abd_R": -4.0 * ones, "hip_rot_R": 20.0 * ones,
        "knee_R": 40.0 * ones, "ankle_R": -5.0 * ones,
        "hip_flex_L": -8.0 * ones, "hip_abd_L": 16.0 * ones, "hip_rot_L": 35.0 * ones,
        "knee_L": 42.0 * ones, "ankle_L": 10.0 * ones,
        "sh_flex_R": 25.0 * ones, "sh_abd_R": 12.0 * ones, "elbow_R": 80.0 * ones,
        "sh_flex_L": -10.0 * ones, "sh_abd_L": 75.0 * ones, "sh_rot_L": 80.0 * ones,
        "elbow_L": 95.0 * ones,
    }


def _fencer_actions(rng: np.random.Generator, times: np.ndarray):
    """Footwork timeline: x offset along the piste (forward +), lunge weight (T,), step lifts."""
    x = np.zeros_like(times)
    lunge = np.zeros_like(times)
    step_front = np.zeros_like(times)
    step_back = np.zeros_like(times)
    t, offset = rng.uniform(0.0, 0.4), 0.0
    end = times[-1] if len(times) else 0.0
    while t < end:
        r = rng.random()
        if r < 0.3:  # lunge: the front foot shoots ~0.9 m forward, hold, recover back
            # The pelvis travels 0.35-0.5 m: what the back leg's extension (hip -8 -> -33 deg,
            # knee 42 -> 4 deg) leaves between it and the planted back foot.
            reach = rng.uniform(0.35, 0.5)
            d_out, hold, d_back = rng.uniform(0.3, 0.4), rng.uniform(0.2, 0.4), rng.uniform(0.4, 0.6)
            go = min_jerk((times - t) / d_out) - min_jerk((times - t - d_out - hold) / d_back)
            x += reach * go
            lunge = np.maximum(lunge, go)
            t += d_out + hold + d_back + rng.uniform(0.2, 0.6)
        elif r < 0.8:  # advance or retreat by one step: front foot leads forward, back foot leads back
            sign = 1.0 if (rng.random() < 0.5 - 0.15 * np.sign(offset)) else -1.0
            length, dur = rng.uniform(0.25, 0.45), rng.uniform(0.3, 0.45)
            x += sign * length * min_jerk((times - t) / dur)
            offset += sign * length
            lead = np.clip(np.sin(np.pi * (times - t) / (0.6 * dur)), 0, None) * ((times - t) < 0.6 * dur)
            trail = np.clip(np.sin(np.pi * (times - t - 0.4 * dur) / (0.6 * dur)), 0, None) * (
                (times - t - 0.4 * dur) < 0.6 * dur)
            (step_front if sign > 0 else step_back)[:] += lead
            (step_back if sign > 0 else step_front)[:] += trail
            t += dur + rng.uniform(0.05, 0.35)
        else:
            t += rng.uniform(0.3, 0.8)
    return x, lunge, np.clip(step_front, 0, 1), np.clip(step_back, 0, 1)


def plan_fencing(rng: np.random.Generator, num_people: int, num_frames: int, fps: float,
                 area: float) -> list[Plan]:
    """Fencing: two fencers face each other on a piste (along world x) and advance, retreat and
    lunge; anyone else is a referee or spectator who walks about beside the piste and watches."""
    times = np.arange(num_frames) / fps
    half = area / 2.0 - BODY_MARGIN_M
    y0 = rng.uniform(-0.5, 0.5)
    gap = rng.uniform(2.6, 3.2)
    plans: list[Plan] = []
    base_pos = []
    for p in range(min(2, num_people)):
        facing = 1.0 if p == 0 else -1.0
        x, lunge, step_f, step_b = _fencer_actions(rng, times)
        px = -facing * gap / 2.0 + facing * x
        base_pos.append(px)
        overlay = {**zero_dofs(num_frames), **_fencing_stance(num_frames)}
        # Lunge: front leg reaches far forward and bends, back leg straightens, sword arm extends.
        overlay["hip_flex_R"] += 45.0 * lunge
        overlay["knee_R"] += 45.0 * lunge
        overlay["hip_flex_L"] -= 25.0 * lunge
        overlay["knee_L"] -= 38.0 * lunge
        overlay["sh_flex_R"] += 60.0 * lunge
        overlay["elbow_R"] -= 75.0 * lunge
        overlay["sh_flex_L"] -= 30.0 * lunge
        overlay["sh_rot_L"] -= 60.0 * lunge
        overlay["elbow_L"] -= 80.0 * lunge
        overlay["spine_pitch"] += 12.0 * lunge
        overlay["hip_flex_R"] += 18.0 * step_f
        overlay["knee_R"] += 22.0 * step_f
        overlay["hip_flex_L"] += 12.0 * step_b
        overlay["knee_L"] += 22.0 * step_b
        heading = np.full(num_frames, 0.0 if facing > 0 else np.pi)
        plans.append(Plan(pos=np.stack([px, np.full(num_frames, y0)], 1), heading=heading,
                          lift=np.zeros(num_frames), overlay=overlay,
                          gait_scale=np.zeros(num_frames), look_around=0.25, plant_feet=False))
    if len(base_pos) == 2:  # keep the fencers at least 1.3 m apart (pelvis to pelvis)
        too_close = np.maximum(0.0, 1.3 - (base_pos[1] - base_pos[0])) / 2.0
        plans[0].pos[:, 0] -= too_close
        plans[1].pos[:, 0] += too_close
    for p in range(2):
        if p < len(plans):
            other = plans[1 - p].pos if len(plans) == 2 else plans[p].pos + [1.0, 0.0]
            plans[p].gaze = np.concatenate([other, np.full((num_frames, 1), 1.3)], axis=1)
    centre = np.mean([pl.pos for pl in plans], axis=0)
    for p in range(2, num_people):
        plans.append(_watcher_plan(rng, num_frames, fps, half, centre, y0, side=1 if p % 2 else -1))
    return plans


def _watcher_plan(rng: np.random.Generator, num_frames: int, fps: float, half: float,
                  centre: np.ndarray, y0: float, side: int) -> Plan:
    """Walks between spots beside the action (1.8-3 m off the piste), stops, watches."""
    times = np.arange(num_frames) / fps
    spot = np.array([rng.uniform(-half * 0.7, half * 0.7), y0 + side * rng.uniform(1.8, 3.0)])
    pos = np.repeat(spot[None], num_frames, axis=0)
    t = rng.uniform(0.0, 1.0)
    end = times[-1] if len(times) else 0.0
    while t < end:
        new = np.array([np.clip(spot[0] + rng.uniform(-2.5, 2.5), -half, half),
                        np.clip(y0 + side * rng.uniform(1.8, 3.0), -half, half)])
        # A minimum-jerk move of length d over dur peaks at 1.875 d / dur: walk at 1.0-1.6 m/s.
        dur = max(0.6, 1.875 * np.hypot(*(new - spot)) / rng.uniform(1.0, 1.6))
        pos += (new - spot)[None] * min_jerk((times - t) / dur)[:, None]
        spot = new
        t += dur + rng.uniform(0.8, 2.0)
    pos = np.clip(pos, -half, half)
    vel = np.gradient(pos, 1.0 / fps, axis=0) if num_frames > 1 else np.zeros((1, 2))
    look = centre - pos
    heading = _heading_follow(vel, float(np.arctan2(look[0, 1], look[0, 0])), 1.0 / fps,
                              np.radians(240.0), min_speed=0.35, face=look)
    gaze = np.concatenate([centre, np.full((num_frames, 1), 1.2)], axis=1)
    return Plan(pos=pos, heading=heading, lift=np.zeros(num_frames), gaze=gaze, look_around=0.8)


# -------------------------------------------------------------------------------- volleyball
def _ready_stance(num_frames: int) -> dict[str, np.ndarray]:
    """Volleyball ready position: knees and hips bent, trunk forward, forearms in front."""
    ones = np.ones(num_frames)
    out = {"spine_pitch": 18.0 * ones, "root_pitch": 8.0 * ones}
    for s in "LR":
        out.update({f"hip_flex_{s}": 32.0 * ones, f"knee_{s}": 45.0 * ones, f"ankle_{s}": 12.0 * ones,
                    f"hip_abd_{s}": 8.0 * ones, f"sh_flex_{s}": 40.0 * ones, f"elbow_{s}": 55.0 * ones,
                    f"sh_abd_{s}": 8.0 * ones})
    return out


def plan_volleyball(rng: np.random.Generator, num_people: int, num_frames: int, fps: float,
                    area: float) -> list[Plan]:
    """Volleyball: two teams either side of a net along world y (x = 0), facing it. Players
    shuffle sideways and back to cover spots, jump to block or spike near the net (arms up,
    0.3-0.55 m high, flight time from ballistics), and watch an imaginary ball."""
    times = np.arange(num_frames) / fps
    half = area / 2.0 - BODY_MARGIN_M
    end = times[-1] if len(times) else 0.0
    # The ball: alternates sides, flying between random spots at 2.5-4 m height.
    ball = np.zeros((num_frames, 3))
    spot = np.array([rng.uniform(-half, -1.0), rng.uniform(-half, half), 1.0])
    t = 0.0
    side = 1.0
    ball[:] = spot
    while t < end:
        new = np.array([side * rng.uniform(1.0, half), rng.uniform(-half, half), 1.0])
        dur = rng.uniform(1.0, 1.8)
        s = np.clip((times - t) / dur, 0, 1)
        arc = (spot + (new - spot)[None] * s[:, None])
        arc[:, 2] += 4.0 * rng.uniform(1.5, 3.0) * s * (1 - s)
        inside = (times >= t) & (times < t + dur)
        ball[inside] = arc[inside]
        ball[times >= t + dur] = new
        spot, side, t = new, -side, t + dur
    paths, lifts, overlays = [], [], []
    for p in range(num_people):
        team = -1.0 if p % 2 == 0 else 1.0
        home = np.array([team * rng.uniform(1.0, half * 0.9), rng.uniform(-half * 0.8, half * 0.8)])
        pos = np.repeat(home[None], num_frames, axis=0)
        lift = np.zeros(num_frames)
        overlay = {**zero_dofs(num_frames), **_ready_stance(num_frames)}
        cur = home.copy()
        t = rng.uniform(0.0, 0.8)
        while t < end:
            if rng.random() < 0.3 and t + 0.4 < end:
                # Jump: 0.3 s crouch with arms back, flight, 0.3 s landing.
                height = rng.uniform(0.3, 0.55)
                flight = 2.0 * np.sqrt(2.0 * height / 9.81)
                crouch = np.clip(np.sin(np.pi * (times - t) / 0.35), 0, None) * ((times >= t) & (times < t + 0.35))
                air_s = (times - t - 0.3) / flight
                air = (air_s >= 0) & (air_s <= 1)
                lift += np.where(air, 4.0 * height * air_s * (1 - air_s), 0.0)
                land = np.clip(np.sin(np.pi * (times - t - 0.3 - flight) / 0.35), 0, None) * (
                    (times >= t + 0.3 + flight) & (times < t + 0.65 + flight))
                arms_up = min_jerk((times - t - 0.2) / 0.25) - min_jerk((times - t - 0.3 - flight) / 0.35)
                spike = rng.random() < 0.5
                for s in "LR":
                    overlay[f"knee_{s}"] += 45.0 * (crouch + land) - 35.0 * air
                    overlay[f"hip_flex_{s}"] += 30.0 * (crouch + land) - 25.0 * air
                    overlay[f"ankle_{s}"] += -25.0 * air
                    overlay[f"sh_flex_{s}"] += -70.0 * crouch + 125.0 * arms_up
                    overlay[f"elbow_{s}"] += -40.0 * arms_up
                if spike:  # the hitting arm cocks back (elbow bent, rotated out), then swings
                    cock = np.clip(arms_up - air_s.clip(0, 1), 0, 1)
                    overlay["elbow_R"] += 70.0 * cock
                    overlay["sh_rot_R"] += 50.0 * cock
                overlay["spine_pitch"] += 10.0 * (crouch + land) - 15.0 * air
                t += 0.3 + flight + 0.5 + rng.uniform(0.3, 1.0)
            else:
                new = np.array([team * rng.uniform(0.8, half), rng.uniform(-half, half)])
                new = cur + np.clip(new - cur, -2.5, 2.5)
                dist = np.hypot(*(new - cur))
                dur = max(0.5, 1.875 * dist / rng.uniform(1.8, 3.0))
                pos += (new - cur)[None] * min_jerk((times - t) / dur)[:, None]
                cur = new
                t += dur + rng.uniform(0.3, 1.2)
        pos[:, 0] = team * np.clip(team * pos[:, 0], 0.6, half)  # stay on the own side of the net
        pos[:, 1] = np.clip(pos[:, 1], -half, half)
        paths.append(pos)
        lifts.append(lift)
        overlays.append(overlay)
    # Teammates do not walk through each other: pelvises kept >= 0.8 m apart, frame by frame.
    all_pos = np.stack(paths, axis=1)
    for i in range(num_frames):
        all_pos[i] = np.clip(_separate(all_pos[i], 0.8), -half, half)
    plans = []
    for p in range(num_people):
        team = -1.0 if p % 2 == 0 else 1.0
        facing = 0.0 if team < 0 else np.pi
        pos = all_pos[:, p]
        pos[:, 0] = team * np.clip(team * pos[:, 0], 0.6, half)
        lift, overlay = lifts[p], overlays[p]
        look = ball[:, :2] - pos
        # Turn towards the ball by up to ~30 deg (sin keeps it continuous when the ball is behind).
        rel = np.arctan2(look[:, 1], look[:, 0]) - facing
        heading = _heading_follow(np.zeros_like(pos), facing, 1.0 / fps, np.radians(200.0),
                                  face=np.stack([np.cos(facing + 0.5 * np.sin(rel)),
                                                 np.sin(facing + 0.5 * np.sin(rel))], axis=1))
        plans.append(Plan(pos=pos, heading=heading, lift=lift, overlay=overlay,
                          gait_scale=np.full(num_frames, 0.8), gaze=ball.copy(), look_around=0.4))
    return plans


PLANNERS = {"tagging": plan_tagging, "fencing": plan_fencing, "volleyball": plan_volleyball}
