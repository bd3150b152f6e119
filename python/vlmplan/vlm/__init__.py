"""Talking to vision-language models: parsing their answers (:mod:`.parse`) and predicting and
budgeting the image tokens a request costs (:mod:`.tokens`)."""

from .parse import ALL_COLOUR_NAMES, EXTRA_COLOUR_WORDS, ParsedAnswer, parse_answer
from .tokens import (gpt4o_resize, image_tokens, qwen25vl_resize, resize_to_budget,
                     size_for_budget)

__all__ = ["ALL_COLOUR_NAMES", "EXTRA_COLOUR_WORDS", "ParsedAnswer", "parse_answer",
           "gpt4o_resize", "image_tokens", "qwen25vl_resize", "resize_to_budget", "size_for_budget"]
