"""What ``eh annotate`` does: register clips as partitions, materialize every annotation asset
(and the ``exports`` group's, which only read them) for each, in-process, against a given
instance, then the ``egoformer`` group (the model trained
on all train clips, then what follows it per clip and over all clips), and summarize the outcome
per asset x clip (clip ``-`` for an unpartitioned asset)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import dagster as dg

from eh_assets.defs.assets._clip_asset import ANNOTATION_GROUP
from eh_assets.defs.assets._export_asset import EXPORTS_GROUP
from eh_assets.defs.checks import RESULT_KEY
from eh_assets.definitions import ASSET_CHECKS, ASSETS, build_resources
from eh_assets.cli.executor_runs import execute_out_of_process
from eh_assets.defs.partitions import CLIPS
from eh_assets.defs.resources import data_root_resource
from eh_assets.run_health import host_tags
from eh_core.capture import CaptureFormatError, slugify

# Bookkeeping entries of the IO manager: not "key figures" of a product.
_NOT_FIGURES = {"bytes", "schema_version"}
_MAX_FIGURES = 6
EGOFORMER_GROUP = "egoformer"
UNPARTITIONED = "-"  # the clip column of an unpartitioned asset


@dataclasses.dataclass(frozen=True)
class Outcome:
    """One asset (or asset check) x clip of an ``eh annotate`` run."""

    asset: str
    clip: str
    # assets: "materialized", "failed", "skipped" (upstream failed), "absent" (an optional
    # product the clip has no input for, e.g. release_annotations without processed_data);
    # checks: "passed", "warned" (failed at WARN severity: reported, not a failure), "failed"
    status: str
    figures: dict[str, float | int | str]
    error: str = ""
    # checks: their figures against their bars (``eh_assets.defs.checks``), e.g. "box_id_accuracy=0.98 (>= 0.99 FAILS)"
    detail: str = ""

    @property
    def ok(self) -> bool:
        return self.status in ("materialized", "passed", "warned", "absent")


def _group(assets: Sequence[object], group: str) -> list[dg.AssetsDefinition]:
    return [a for a in assets if isinstance(a, dg.AssetsDefinition) and group in a.group_names_by_key.values()]


def _check_names(only: Sequence[str], assets: Sequence[object]) -> None:
    known = {k.to_user_string() for g in (ANNOTATION_GROUP, EXPORTS_GROUP, EGOFORMER_GROUP)
             for a in _group(assets, g) for k in a.keys}
    unknown = sorted(set(only) - known)
    if unknown:
        raise ValueError(f"unknown asset(s) {unknown}; annotation assets: {', '.join(sorted(known))}")


def _wanted(only: Sequence[str], assets: Sequence[object]) -> set[dg.AssetKey]:
    """The keys of ``only`` and everything upstream of them, over all ``assets``."""
    every = [a for a in assets if isinstance(a, dg.AssetsDefinition)]
    return set(dg.AssetSelection.assets(*only).upstream().resolve(every))


def _with_checks(picked: list[dg.AssetsDefinition], checks: Sequence[object]) -> list[dg.AssetsDefinition]:
    picked_keys = {k for a in picked for k in a.keys}
    return picked + [c for c in checks if {k.asset_key for k in c.check_keys} <= picked_keys]


def annotation_assets(only: Sequence[str] = (), assets: Sequence[object] | None = None,
                      checks: Sequence[object] | None = None) -> list[dg.AssetsDefinition]:
    """Every asset and asset check of the ``annotation`` and ``exports`` groups (all partitioned
    by clip; the exports read only annotation products, so they run in the same per-clip run).

    ``only``: asset names (annotation, exports or egoformer assets); then just the per-clip
    assets they need (themselves and everything upstream, with checks). Raises ValueError naming an unknown
    asset. ``assets`` / ``checks``: the definitions to pick from (default: the code location's).
    """
    assets = ASSETS if assets is None else assets
    picked = _group(assets, ANNOTATION_GROUP) + _group(assets, EXPORTS_GROUP)
    if only:
        _check_names(only, assets)
        wanted = _wanted(only, assets)
        picked = [a for a in picked if set(a.keys) & wanted]
    return _with_checks(picked, ASSET_CHECKS if checks is None else checks)


def egoformer_stages(only: Sequence[str] = (), assets: Sequence[object] | None = None
                     ) -> list[tuple[bool, list[dg.AssetsDefinition]]]:
    """The ``egoformer`` group's assets (all, or those ``only`` needs) in the order they can run:
    a list of (partitioned, assets) stages. Each stage holds assets of one kind — unpartitioned
    (run once over every clip, e.g. ``egoformer_model``) or partitioned by clip (run per clip,
    e.g. ``egoformer_tracks``) — and a stage only needs earlier stages and the annotation assets.
    Generic over whatever the group holds: an asset's stage is the number of kind changes on its
    longest upstream path inside the group.
    """
    assets = ASSETS if assets is None else assets
    picked = _group(assets, EGOFORMER_GROUP)
    if only:
        _check_names(only, assets)
        wanted = _wanted(only, assets)
        picked = [a for a in picked if set(a.keys) & wanted]
    by_key = {k: a for a in picked for k in a.keys}
    level: dict[dg.AssetsDefinition, tuple[int, bool]] = {}

    def place(a: dg.AssetsDefinition) -> int:
        if a not in level:
            partitioned = a.partitions_def is not None
            parents = {by_key[d] for k in a.keys for d in a.asset_deps[k] if d in by_key and by_key[d] is not a}
            stage = 0 if partitioned else -1  # unpartitioned first when nothing orders them
            for p in parents:
                p_stage = place(p)
                stage = max(stage, p_stage + (0 if (p.partitions_def is not None) == partitioned else 1))
            level[a] = (stage, partitioned)
        return level[a][0]

    for a in picked:
        place(a)
    stages: dict[int, list[dg.AssetsDefinition]] = {}
    for a in picked:
        stages.setdefault(level[a][0], []).append(a)
    return [(level[group[0]][1], group) for _, group in sorted(stages.items())]


def find_clips(data_root: Path, wanted: Sequence[str] = ()) -> dict[str, Path]:
    """Partition key -> capture folder under ``data_root``, restricted to ``wanted``.

    A wanted clip is a partition key (``tagging-clip_a``) or, when unambiguous, a capture
    folder's own name (``clip_a``). Raises CaptureFormatError (naming the folder) for a missing
    data root, no captures, or an unknown ``wanted`` clip.
    """
    captures = data_root_resource(data_root).captures()
    if not wanted:
        return captures
    by_name: dict[str, list[str]] = {}
    for key, folder in captures.items():
        by_name.setdefault(_slug_or_blank(folder.name), []).append(key)
    picked: dict[str, Path] = {}
    unknown = []
    for name in wanted:
        slug = _slug_or_blank(name)
        keys = [slug] if slug in captures else by_name.get(slug, [])
        if len(keys) != 1:
            unknown.append(name)
            continue
        picked[keys[0]] = captures[keys[0]]
    if unknown:
        raise CaptureFormatError(
            data_root, f"no clip (or several) for {unknown} here; clips: {', '.join(sorted(captures))}"
        )
    return picked


def _slug_or_blank(name: str) -> str:
    try:
        return slugify(name)
    except ValueError:  # nothing usable in it: it cannot name a clip
        return ""


def annotate_clips(
    instance: dg.DagsterInstance,
    data_root: Path,
    clips: Sequence[str],
    storage_root: str | Path | None = None,
    log_level: str = "CRITICAL",
    only: Sequence[str] = (),
    assets: Sequence[object] | None = None,
    checks: Sequence[object] | None = None,
    resources: dict[str, object] | None = None,
    estimators: str | None = None,
    reuse_root: Path | None = None,
    sequence_config: Path | None = None,
    executor: str = "in_process",
    scheduler: str | None = None,
) -> list[Outcome]:
    """Register ``clips`` (partition keys), materialize the annotation assets for each one, then
    the ``egoformer`` group stage by stage (:func:`egoformer_stages`): an unpartitioned stage
    once (it reads every registered clip's products), a partitioned one per clip. ``only``: just
    these assets and their upstream (see :func:`annotation_assets`).

    One in-process run per clip and stage; a failure in one clip does not stop the others, and an
    egoformer asset whose upstream failed is reported ``skipped``. Dagster's own log goes to the
    console at ``log_level`` (CRITICAL: only this command's summary is printed). ``assets``,
    ``checks``, ``resources``: the definitions to run (default: the code location's).
    ``estimators``: the Config choice of boxes_2d's detector and poses_2d's estimator (``auto``,
    ``simulated``, ``blazepose``, ``onnx``; None: each asset's default). ``reuse_root``: another
    run's storage; the products of assets upstream of boxes_2d (which no estimator choice
    changes) are copied from there, where present, instead of being recomputed.
    ``sequence_config``: an official-style sequence YAML given to ``clip_manifest`` (its Config
    ``sequence_config``) for every clip; None: each clip's own, if it has one.

    ``executor``: ``in_process`` (``dg.materialize`` here), else ``multiprocess`` or ``dask`` (with
    ``scheduler``, a Dask scheduler address) through the code location's own job
    (eh_assets/cli/executor_runs.py); those take the code location's definitions only.
    """
    if executor != "in_process" and (assets is not None or checks is not None or resources is not None):
        raise ValueError(f"executor {executor!r} runs the code location's own definitions, not given ones")
    known = set(instance.get_dynamic_partitions(CLIPS))
    new = [c for c in clips if c not in known]
    if new:
        instance.add_dynamic_partitions(CLIPS, new)
    every = list(ASSETS if assets is None else assets)
    every_checks = list(ASSET_CHECKS if checks is None else checks)
    per_clip = annotation_assets(only, every, every_checks)
    stages = egoformer_stages(only, every)
    if resources is None:
        resources = build_resources(data_root=data_root, storage_root=storage_root)
    run_config: dict = {"loggers": {"console": {"config": {"log_level": log_level}}}}
    ops = _estimator_ops(per_clip, estimators) if estimators else {}
    if sequence_config is not None and any(isinstance(a, dg.AssetsDefinition) and a.node_def.name == "clip_manifest"
                                           for a in per_clip):
        ops["clip_manifest"] = {"config": {"sequence_config": str(sequence_config)}}
    clip_config = dict(run_config, ops=ops) if ops else run_config
    outcomes: list[Outcome] = []
    for clip in clips:
        run_assets = per_clip
        if reuse_root is not None:
            run_assets = _reuse_upstream(per_clip, reuse_root, resources, clip)
        if executor != "in_process":
            with execute_out_of_process(instance, [k for a in run_assets for k in a.keys], clip,
                                        _ops_of(clip_config, run_assets),
                                        {"eh/command": "annotate", **host_tags()}, executor, scheduler,
                                        data_root, storage_root) as result:
                outcomes += _outcomes(result, run_assets, clip)
            continue
        result = dg.materialize(
            per_clip,
            selection=None if run_assets is per_clip else [k for a in run_assets for k in a.keys],
            instance=instance,
            resources=resources,
            partition_key=clip,
            raise_on_error=False,
            run_config=_ops_of(clip_config, run_assets),
            tags={"eh/command": "annotate", **host_tags()},
        )
        outcomes += _outcomes(result, run_assets, clip)
    graph = [a for a in every if isinstance(a, dg.AssetsDefinition)]
    for partitioned, stage in stages:
        for clip in (clips if partitioned else [UNPARTITIONED]):
            blocked = _failed_upstream(stage, graph, outcomes, clip)
            if blocked:
                outcomes += _skipped(stage, clip, f"not run: upstream {', '.join(blocked)} failed")
                continue
            if executor != "in_process":
                with execute_out_of_process(instance, [k for a in stage for k in a.keys],
                                            clip if partitioned else None, run_config,
                                            {"eh/command": "annotate", **host_tags()}, executor, scheduler,
                                            data_root, storage_root) as result:
                    outcomes += _outcomes(result, stage, clip)
                continue
            result = dg.materialize(
                [*graph, *every_checks],
                selection=dg.AssetSelection.assets(*(k for a in stage for k in a.keys)),
                instance=instance,
                resources=resources,
                partition_key=clip if partitioned else None,
                raise_on_error=False,
                run_config=run_config,
                tags={"eh/command": "annotate", **host_tags()},
            )
            outcomes += _outcomes(result, stage, clip)
    return outcomes


# The assets whose Config picks an estimator, and the field that does.
ESTIMATOR_FIELDS = {"boxes_2d": "detector", "poses_2d": "estimator"}


# cylinders' detector finds the people of an exo-only capture (no wearers; it reads no detector on a
# wearer capture): the same choice as boxes_2d's, where it supports it (no ONNX path there).
EXO_ONLY_DETECTOR = ("cylinders", "detector", ("simulated", "blazepose"))


def _estimator_ops(assets: Sequence[object], choice: str) -> dict:
    names = {a.node_def.name for a in assets if isinstance(a, dg.AssetsDefinition)}
    ops = {op: {"config": {field: choice}} for op, field in ESTIMATOR_FIELDS.items() if op in names}
    op, field, supported = EXO_ONLY_DETECTOR
    if op in names and choice in supported:
        ops[op] = {"config": {field: choice}}
    return ops


def _ops_of(run_config: dict, assets: Sequence[object]) -> dict:
    """``run_config`` with op config only for ``assets`` (a run that reuses products selects fewer)."""
    if "ops" not in run_config:
        return run_config
    names = {a.node_def.name for a in assets if isinstance(a, dg.AssetsDefinition)}
    ops = {op: cfg for op, cfg in run_config["ops"].items() if op in names}
    return {**{k: v for k, v in run_config.items() if k != "ops"}, **({"ops": ops} if ops else {})}


def _reuse_upstream(assets: list[dg.AssetsDefinition], reuse_root: Path, resources: dict[str, object],
                    clip: str) -> list[dg.AssetsDefinition]:
    """Copy the products of ``assets`` upstream of boxes_2d from ``reuse_root`` into this run's
    storage (atomically) where present; the assets still to run."""
    from eh_assets.defs.assets._clip_asset import PRODUCT_IO_MANAGER_KEY
    from eh_assets.defs.io_manager import product_path
    from eh_core.storage import atomic_writer

    every = [a for a in assets if isinstance(a, dg.AssetsDefinition)]
    changed = set(dg.AssetSelection.assets(*ESTIMATOR_FIELDS).downstream().resolve(every)) if any(
        dg.AssetKey(n) in {k for a in every for k in a.keys} for n in ESTIMATOR_FIELDS) else set()
    target = resources[PRODUCT_IO_MANAGER_KEY].storage.location()  # a path or a URL (eh_core.storage)
    keep = []
    for a in every:
        source = [product_path(Path(reuse_root), k, clip) for k in a.keys]
        if set(a.keys) & changed or not all(p.is_file() for p in source):
            keep.append(a)
            continue
        for k, path in zip(a.keys, source):
            with atomic_writer(product_path(target, k, clip)) as out:
                out.write(path.read_bytes())
    return keep


def _failed_upstream(stage: list[dg.AssetsDefinition], graph: list[dg.AssetsDefinition],
                     outcomes: Sequence[Outcome], clip: str) -> list[str]:
    """Upstream assets of ``stage`` that did not materialize: in any clip for an unpartitioned
    stage (it reads them all), in ``clip`` or an unpartitioned run for a partitioned one."""
    keys = [k for a in stage for k in a.keys]
    upstream = {k.to_user_string() for k in dg.AssetSelection.assets(*keys).upstream().resolve(graph)} - {
        k.to_user_string() for k in keys}
    bad = {o.asset for o in outcomes if o.asset in upstream and o.status in ("failed", "skipped")
           and (clip == UNPARTITIONED or o.clip in (clip, UNPARTITIONED))}
    return sorted(bad)


def _skipped(stage: list[dg.AssetsDefinition], clip: str, why: str) -> list[Outcome]:
    out = []
    for a in stage:
        out += [Outcome(k.to_user_string(), clip, "skipped", {}, why) for k in a.keys]
        out += [Outcome(f"{ck.asset_key.to_user_string()}:{ck.name}", clip, "skipped", {}, why)
                for ck in sorted(a.check_keys, key=lambda k: k.to_user_string())]
    return out


def _outcomes(result: dg.ExecuteInProcessResult, assets: list[dg.AssetsDefinition], clip: str) -> list[Outcome]:
    materialized = {
        e.asset_key: e.step_materialization_data.materialization.metadata
        for e in result.get_asset_materialization_events()
    }
    failed_steps = {e.step_key: _root_message(e.step_failure_data.error) for e in result.get_step_failure_events()}
    succeeded = {e.step_key for e in result.get_step_success_events()}
    checks = {e.asset_check_key: e for e in result.get_asset_check_evaluations()}
    out: list[Outcome] = []
    for a in assets:
        step_error = failed_steps.get(a.node_def.name)
        for key in a.keys:
            name = key.to_user_string()
            if key in materialized:
                out.append(Outcome(name, clip, "materialized", _figures(materialized[key])))
            elif step_error is not None:
                out.append(Outcome(name, clip, "failed", {}, step_error))
            elif a.node_def.name in succeeded:  # ran, and its output is optional
                out.append(Outcome(name, clip, "absent", {}, "no output: nothing to read for this clip"))
            else:
                out.append(Outcome(name, clip, "skipped", {}, "not run: an upstream asset failed"))
        for ck in sorted(a.check_keys, key=lambda k: k.to_user_string()):
            name = f"{ck.asset_key.to_user_string()}:{ck.name}"
            ev = checks.get(ck)
            if ev is not None:
                status = "passed" if ev.passed else (
                    "warned" if ev.severity == dg.AssetCheckSeverity.WARN else "failed")
                detail = _check_detail(ev.metadata)
                error = "" if ev.passed else f"check failed ({ev.severity.value})" + (f": {detail}" if detail else "")
                out.append(Outcome(name, clip, status, _figures(ev.metadata), error, detail))
            elif step_error is not None:
                out.append(Outcome(name, clip, "failed", {}, step_error))
            else:
                out.append(Outcome(name, clip, "skipped", {}, "not run: its asset failed"))
    return out


# Text entries the summary shows before the figures: which estimator made the product.
_LABELS = ("detector", "estimator")


def _figures(metadata: dict[str, dg.MetadataValue]) -> dict[str, float | int | str]:
    figures: dict[str, float | int | str] = {}
    for name in _LABELS:
        raw = getattr(metadata.get(name), "value", metadata.get(name))
        if isinstance(raw, str):
            figures[name] = raw
    for name, value in metadata.items():
        raw = getattr(value, "value", value)
        if name in _NOT_FIGURES or name.startswith("dagster/") or isinstance(raw, bool):
            continue
        if isinstance(raw, (int, float)):
            figures[name] = raw
        if len(figures) == _MAX_FIGURES + sum(isinstance(v, str) for v in figures.values()):
            break
    return figures


def _check_detail(metadata: dict[str, dg.MetadataValue]) -> str:
    """A check's figures against its bars: ``result`` (``eh_assets.defs.checks.bar_check``), else its
    numeric figures (a check written without ``bar_check``)."""
    value = metadata.get(RESULT_KEY)
    if value is not None:
        return str(getattr(value, "value", value))
    return "  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in _figures(metadata).items())


def _root_message(error: object) -> str:
    """The innermost cause of a Dagster step error, e.g. ``CaptureFormatError: /x/y.txt:3: ...``."""
    while getattr(error, "cause", None) is not None:
        error = error.cause  # type: ignore[attr-defined]
    cls = getattr(error, "cls_name", None)
    message = str(getattr(error, "message", error)).strip().splitlines()
    text = message[0] if message else ""
    # SerializableErrorInfo.message reads "module.Class: text"; keep just "Class: text".
    head, sep, rest = text.partition(": ")
    if sep and cls and head.endswith(cls):
        return f"{cls}: {rest}"
    return text


def format_summary(outcomes: Sequence[Outcome]) -> str:
    """A plain-text table: asset, clip, status, key figures; errors listed below it."""
    def figures(o: Outcome) -> str:
        if o.detail:  # a check's result, passed or not: its figures and bars
            return o.detail
        if not o.ok:
            return "see error below" if o.status == "failed" else o.error
        return "  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in o.figures.items())

    header = ("asset", "clip", "status", "key figures")
    rows = [(o.asset, o.clip, o.status, figures(o)) for o in outcomes]
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(3)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths)) + "  " + header[3]]
    lines.append("  ".join("-" * w for w in widths) + "  " + "-" * len(header[3]))
    lines += ["  ".join(str(c).ljust(w) for c, w in zip(r, widths)) + "  " + r[3] for r in rows]
    errors = [o for o in outcomes if o.status == "failed"]
    warnings = [o for o in outcomes if o.status == "warned"]
    if errors or warnings:
        lines.append("")
        lines += [f"warning: {o.asset} [{o.clip}]: {o.error}" for o in warnings]
        lines += [f"error: {o.asset} [{o.clip}]: {o.error}" for o in errors]
    ok = sum(o.ok for o in outcomes)
    clips = {o.clip for o in outcomes} - {UNPARTITIONED}
    lines.append(f"\n{ok}/{len(outcomes)} succeeded over {len(clips)} clip(s)")
    return "\n".join(lines)
