"""Reading VLM answers: the video-level decision and per-frame completion scores of CoRe's labeling prompt."""

from __future__ import annotations

import re
from dataclasses import dataclass

from corerl.errors import ParseError


@dataclass(frozen=True)
class VideoPreference:
    """A parsed labeling answer.

    Attributes:
        decision: ``"A"``, ``"B"``, or None for "incomparable" (-1).
        scores_a: Per-frame completion scores of clip A, each in [0, 1].
        scores_b: Per-frame completion scores of clip B.
    """

    decision: str | None
    scores_a: tuple[float, ...]
    scores_b: tuple[float, ...]


_NUMBER = r"-?\d+(?:\.\d+)?%?"
# "decision", then any markup (#, *, :, spaces, "is", "video", "clip"), then the answer token
_DECISION = re.compile(
    r"decision\s*[#*_:\s]*(?:is\s*)?[#*_:\s-]*(?:(?:video\s*)?clip\s*|video\s*)?[*_\s]*"
    r"(-\s*1|\bA\b|\bB\b|none\b|incomparable\b|tie\b|equal\b|neither\b|no\s+preference\b)",
    re.IGNORECASE,
)
_SCORES = re.compile(
    r"(?:^|[\s*_(\-|,;])(?:video\s*clip\s*|video\s*|clip\s*)?(A|B)\s*[*_]*\s*[:=]\s*[*_]*\s*[\[(]?\s*"
    rf"((?:{_NUMBER})(?:\s*[,;]?\s*(?:{_NUMBER}))*)\s*[\])]?",
    re.IGNORECASE | re.MULTILINE,
)


def _numbers(text: str) -> tuple[float, ...]:
    values = []
    for token in re.findall(_NUMBER, text):
        value = float(token.rstrip("%")) / (100.0 if token.endswith("%") else 1.0)
        if not 0.0 <= value <= 1.0:
            raise ParseError(f"completion score {token} outside [0, 1]")
        values.append(value)
    return tuple(values)


def parse_video_preference(text: str) -> VideoPreference:
    """Parse the labeling answer; accepts markdown, ``#decision#:``, ``**decision#:**``, prose and bracket variants.

    Raises:
        ParseError: No decision, or no scores for one of the clips, or a score outside [0, 1].
    """
    if not isinstance(text, str) or not text.strip():
        raise ParseError("empty answer")
    decisions = list(_DECISION.finditer(text))
    if not decisions:
        raise ParseError("no decision (A, B or -1) found in the answer")
    last = decisions[-1]  # a model may restate the format before answering; its final decision counts
    token = re.sub(r"\s+", "", last.group(1)).upper()
    decision = token if token in ("A", "B") else None
    found: dict[str, tuple[float, ...]] = {}
    problems: list[str] = []
    for region in (text[last.end() :], text):  # scores after the decision first, anywhere as a fallback
        for match in _SCORES.finditer(region):
            clip = match.group(1).upper()
            if clip not in found:
                try:
                    found[clip] = _numbers(match.group(2))
                except ParseError as err:  # e.g. "clip A: 3 frames ..." in prose; a later match may be the list
                    problems.append(f"clip {clip}: {err}")
        if "A" in found and "B" in found:
            break
    for clip in ("A", "B"):
        if clip not in found:
            detail = f" ({'; '.join(problems)})" if problems else ""
            raise ParseError(f"no per-frame completion scores for clip {clip}{detail}")
    return VideoPreference(decision, found["A"], found["B"])


_CHOICE = re.compile(r"(?<![\w.])(-\s*1|0|1)(?![\w%]|\.\d)")


def parse_image_preference(text: str) -> float:
    """Read RL-VLM-F's second-stage answer: 0 (image 1 better), 1 (image 2 better) or -1 (no difference).

    Returns the label y (0, 1 or 0.5). A bare answer line wins; otherwise the answer must contain exactly one
    distinct choice token, so that prose naming "Image 1" and "Image 2" is never read as a decision.

    Raises:
        ParseError: Empty answer, no choice, or conflicting choices.
    """
    if not isinstance(text, str) or not text.strip():
        raise ParseError("empty answer")
    for line in text.strip().splitlines():
        bare = line.strip().strip("*`#_ .:").lower().removeprefix("answer").strip("*`#_ .:")
        if bare in ("0", "1", "-1", "- 1"):
            return {"0": 0.0, "1": 1.0}.get(bare, 0.5)
    cleaned = re.sub(r"image\s*[12]", " ", text, flags=re.IGNORECASE)
    tokens = {re.sub(r"\s+", "", m.group(1)) for m in _CHOICE.finditer(cleaned)}
    if len(tokens) != 1:
        raise ParseError(f"expected one of 0, 1, -1 in the answer, found {sorted(tokens) or 'none'}")
    return {"0": 0.0, "1": 1.0, "-1": 0.5}[tokens.pop()]


RATING_NAMES = {2: ("bad", "good"), 3: ("bad", "average", "good")}


def parse_rating(text: str, classes: int) -> int:
    """Read ERL-VLM's rating answer as a class index (0 = bad ... classes-1 = good).

    Raises:
        ParseError: No rating word, or two different ones.
    """
    if not isinstance(text, str) or not text.strip():
        raise ParseError("empty answer")
    names = RATING_NAMES[classes]
    found = {m.group(0).lower() for m in re.finditer(r"\b(" + "|".join(names) + r")\b", text, re.IGNORECASE)}
    if len(found) != 1:
        raise ParseError(f"expected exactly one of {', '.join(names)} in the answer, found {sorted(found) or 'none'}")
    return names.index(found.pop())
