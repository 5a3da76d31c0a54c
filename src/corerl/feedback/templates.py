"""The prompt templates (``feedback/prompts/*.txt``): the paper's templates, written in our own words."""

from functools import cache
from importlib import resources


@cache
def load_prompt(name: str) -> str:
    """Text of ``prompts/<name>``."""
    return resources.files("corerl.feedback").joinpath("prompts", name).read_text()
