"""Evaluation: run a scorer with a query method over a built dataset and record every answer.

``vlmplan eval --dataset DIR --scorer geometric|random|openai [--method single] --out FILE``

- ``geometric`` / ``random``: the offline scorers (no model; ``geometric`` on generated data is a
  consistency check, not a result);
- ``openai``: any OpenAI-compatible server (vLLM, SGLang, Ollama, LM Studio, OpenAI) through
  :class:`vlmplan.vlm.scorer.VLMScorer` (``--base-url``/``$OPENAI_BASE_URL``, ``--model``,
  ``--api-key-env``), with the query method's images and prompts, answers cached in SQLite
  (``--cache``, default beside the records), ``--max-image-tokens`` resizing images to a token
  budget first; or through batch files (``--write-batch``, ``--read-batch``);
- any scorer registered with :func:`vlmplan.scoring.register_scorer`.

Every item is shown to the scorer as the dataset holds it (:meth:`vlmplan.Dataset.shown`). A VLM
run keeps every request of the run in one pool of ``--concurrency`` requests in flight
(:mod:`.run`). The records file (:mod:`vlmplan.records`) starts with the run's manifest
(:class:`~vlmplan.records.RunManifest`, :mod:`.manifest`) and gets one
:class:`~vlmplan.records.EvalRecord` per item as each finishes, so a killed run resumes where it
stopped: items already answered are skipped, items that ended in error are asked again, cached
answers are not paid for twice, and a file of another configuration is refused.

Modules: :mod:`.run` (running, resuming), :mod:`.manifest` (run configuration), :mod:`.subset`
(``--limit``), :mod:`.summary` (figures, the budget sweep).
"""

from .manifest import dataset_identity, run_manifest
from .run import EvalRun, evaluate, evaluate_item, make_scorer, run_eval, scored_record
from .subset import stratified_subset
from .summary import summarize, sweep, sweep_point

__all__ = [
    "EvalRun",
    "evaluate",
    "run_eval",
    "evaluate_item",
    "scored_record",
    "make_scorer",
    "summarize",
    "sweep",
    "sweep_point",
    "stratified_subset",
    "run_manifest",
    "dataset_identity",
]
