"""The run manifest of an eval run (:class:`vlmplan.records.RunManifest`): what decides its
answers, compared when a records file is resumed."""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
from typing import Any

from ..dataset import Dataset
from ..errors import RecordsError
from ..records import RunManifest, diff_configs
from ..vlm.methods import load_template

_SHOWN_FIELDS = ("id", "problem_key", "instruction", "colours", "images")


def dataset_identity(ds: Dataset) -> dict[str, Any]:
    """What identifies the dataset's items as a model sees them: the sha256 of the config it was
    built from (the same config builds the same images and instructions), else of the items' ids,
    instructions, colours and image files. True colours are left out on purpose: a truth a human
    annotation corrects after a run is re-graded on resume, not a different dataset."""
    config = ds.config
    if config is not None:
        blob = json.dumps(config.to_dict(), sort_keys=True, separators=(",", ":"), default=str)
        return {"config_sha256": hashlib.sha256(blob.encode("utf-8")).hexdigest()}
    h = hashlib.sha256()
    for item in ds.items:
        rec = item.to_record()
        h.update(json.dumps({k: rec[k] for k in _SHOWN_FIELDS}, sort_keys=True).encode("utf-8"))
    return {"items_sha256": h.hexdigest()}


def template_hashes(names: list[str], templates_dir: Any) -> dict[str, str]:
    return {n: hashlib.sha256(load_template(n, templates_dir).encode("utf-8")).hexdigest()[:16] for n in names}


def run_manifest(config: dict[str, Any], ds: Dataset, info: dict[str, Any] | None = None) -> RunManifest:
    """The manifest of a run: ``config`` plus the dataset's identity and the vlmplan version;
    ``info`` plus the dataset's path and manifest fingerprint and the start time."""
    from .._core import __version__

    full = dict(config, dataset=dataset_identity(ds), vlmplan=__version__)
    extra = {
        "started_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "dataset_path": str(ds.root),
        "dataset_fingerprint": ds.fingerprint(),
        "dataset_items": len(ds),
    }
    return RunManifest.of(full, dict(extra, **(info or {})))


def check_resumable(path: Any, found: dict[str, RunManifest], ours: RunManifest, n_records: int) -> None:
    """Refuses (:class:`RecordsError`) to append to a records file of another configuration."""
    if not found:
        if n_records:
            raise RecordsError(
                f"{path} holds {n_records} records without a run manifest (written by an older vlmplan "
                f"or by hand), so it cannot be resumed safely; use a new --out"
            )
        return
    for m in found.values():
        if m.run_id == ours.run_id:
            continue
        diffs = diff_configs(m.config, ours.config)
        shown = "; ".join(f"{k}: {_short(a)} in the file, {_short(b)} now" for k, a, b in diffs[:4])
        more = f" (and {len(diffs) - 4} more)" if len(diffs) > 4 else ""
        raise RecordsError(
            f"{path} holds a run with another configuration ({shown}{more}); "
            f"use a new --out for this one (or delete the file to start over)"
        )


def _short(v: Any) -> str:
    text = json.dumps(v)
    return text if len(text) <= 40 else text[:37] + "..."
