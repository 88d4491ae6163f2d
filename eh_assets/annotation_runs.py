"""What ``eh annotate`` does: register clips as partitions, materialize every annotation asset
for each, in-process, against a given instance, and summarize the outcome per asset x clip."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import dagster as dg

from eh_assets.assets._clip_asset import ANNOTATION_GROUP
from eh_assets.definitions import ASSET_CHECKS, ASSETS, build_resources
from eh_assets.partitions import CLIPS
from eh_assets.resources import data_root_resource
from eh_core.capture import CaptureFormatError, slugify

# Bookkeeping entries of the IO manager: not "key figures" of a product.
_NOT_FIGURES = {"bytes", "schema_version"}
_MAX_FIGURES = 6


@dataclasses.dataclass(frozen=True)
class Outcome:
    """One asset (or asset check) x clip of an ``eh annotate`` run."""

    asset: str
    clip: str
    # assets: "materialized", "failed", "skipped" (upstream failed);
    # checks: "passed", "warned" (failed at WARN severity: reported, not a failure), "failed"
    status: str
    figures: dict[str, float | int]
    error: str = ""

    @property
    def ok(self) -> bool:
        return self.status in ("materialized", "passed", "warned")


def annotation_assets(only: Sequence[str] = ()) -> list[dg.AssetsDefinition]:
    """Every asset and asset check of the ``annotation`` group (all partitioned by clip).

    ``only``: asset names; then just those assets and everything upstream of them (with checks).
    Raises ValueError naming an unknown asset.
    """
    picked = [
        a for a in ASSETS
        if isinstance(a, dg.AssetsDefinition) and ANNOTATION_GROUP in a.group_names_by_key.values()
    ]
    if only:
        known = {k.to_user_string() for a in picked for k in a.keys}
        unknown = sorted(set(only) - known)
        if unknown:
            raise ValueError(f"unknown asset(s) {unknown}; annotation assets: {', '.join(sorted(known))}")
        wanted = dg.AssetSelection.assets(*only).upstream().resolve(picked)
        picked = [a for a in picked if set(a.keys) & wanted]
    picked_keys = {k for a in picked for k in a.keys}
    checks = [c for c in ASSET_CHECKS if {k.asset_key for k in c.check_keys} <= picked_keys]
    return picked + checks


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
    storage_root: Path | None = None,
    log_level: str = "CRITICAL",
    only: Sequence[str] = (),
) -> list[Outcome]:
    """Register ``clips`` (partition keys) and materialize the annotation assets for each one
    (``only``: just these assets and their upstream, see :func:`annotation_assets`).

    One in-process run per clip; a failure in one clip does not stop the others. Dagster's own
    log goes to the console at ``log_level`` (CRITICAL: only this command's summary is printed).
    """
    known = set(instance.get_dynamic_partitions(CLIPS))
    new = [c for c in clips if c not in known]
    if new:
        instance.add_dynamic_partitions(CLIPS, new)
    assets = annotation_assets(only)
    resources = build_resources(data_root=data_root, storage_root=storage_root)
    run_config = {"loggers": {"console": {"config": {"log_level": log_level}}}}
    outcomes: list[Outcome] = []
    for clip in clips:
        result = dg.materialize(
            assets,
            instance=instance,
            resources=resources,
            partition_key=clip,
            raise_on_error=False,
            run_config=run_config,
            tags={"eh/command": "annotate"},
        )
        outcomes += _outcomes(result, assets, clip)
    return outcomes


def _outcomes(result: dg.ExecuteInProcessResult, assets: list[dg.AssetsDefinition], clip: str) -> list[Outcome]:
    materialized = {
        e.asset_key: e.step_materialization_data.materialization.metadata
        for e in result.get_asset_materialization_events()
    }
    failed_steps = {e.step_key: _root_message(e.step_failure_data.error) for e in result.get_step_failure_events()}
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
            else:
                out.append(Outcome(name, clip, "skipped", {}, "not run: an upstream asset failed"))
        for ck in sorted(a.check_keys, key=lambda k: k.to_user_string()):
            name = f"{ck.asset_key.to_user_string()}:{ck.name}"
            ev = checks.get(ck)
            if ev is not None:
                status = "passed" if ev.passed else (
                    "warned" if ev.severity == dg.AssetCheckSeverity.WARN else "failed")
                out.append(Outcome(name, clip, status, _figures(ev.metadata),
                                   "" if ev.passed else f"check failed ({ev.severity.value})"))
            elif step_error is not None:
                out.append(Outcome(name, clip, "failed", {}, step_error))
            else:
                out.append(Outcome(name, clip, "skipped", {}, "not run: its asset failed"))
    return out


def _figures(metadata: dict[str, dg.MetadataValue]) -> dict[str, float | int]:
    figures: dict[str, float | int] = {}
    for name, value in metadata.items():
        raw = getattr(value, "value", value)
        if name in _NOT_FIGURES or name.startswith("dagster/") or isinstance(raw, bool):
            continue
        if isinstance(raw, (int, float)):
            figures[name] = raw
        if len(figures) == _MAX_FIGURES:
            break
    return figures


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
    lines.append(f"\n{ok}/{len(outcomes)} succeeded over {len({o.clip for o in outcomes})} clip(s)")
    return "\n".join(lines)
