"""A person as the teacher: the local labeling page (``--teacher human``, docs/human-teacher.md)."""

from corerl.feedback.human.answers import HumanAnswers
from corerl.feedback.human.server import Item, LabelingPage
from corerl.feedback.human.teacher import HumanTeacher

__all__ = ["HumanAnswers", "HumanTeacher", "Item", "LabelingPage"]
