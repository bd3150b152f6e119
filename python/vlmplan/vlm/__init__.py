"""Talking to vision-language models: an OpenAI-compatible client with retries, concurrency and a
SQLite response cache (:mod:`.client`, :mod:`.cache`), the query methods and prompts
(:mod:`.methods`), parsing answers (:mod:`.parse`), and predicting and budgeting the image tokens
a request costs (:mod:`.tokens`)."""

from .cache import ResponseCache
from .client import (
    AsyncVLMClient,
    ClientConfig,
    Completion,
    Query,
    VLMBadResponse,
    VLMClient,
    VLMError,
    VLMHTTPError,
    VLMTimeout,
)
from .methods import METHODS, QueryMethod, Request, run_method
from .parse import ALL_COLOUR_NAMES, EXTRA_COLOUR_WORDS, ParsedAnswer, parse_answer
from .tokens import gpt4o_resize, image_tokens, qwen25vl_resize, resize_to_budget, size_for_budget

__all__ = [
    "AsyncVLMClient",
    "ClientConfig",
    "Completion",
    "Query",
    "ResponseCache",
    "VLMClient",
    "VLMError",
    "VLMHTTPError",
    "VLMTimeout",
    "VLMBadResponse",
    "METHODS",
    "QueryMethod",
    "Request",
    "run_method",
    "ALL_COLOUR_NAMES",
    "EXTRA_COLOUR_WORDS",
    "ParsedAnswer",
    "parse_answer",
    "gpt4o_resize",
    "image_tokens",
    "qwen25vl_resize",
    "resize_to_budget",
    "size_for_budget",
]
