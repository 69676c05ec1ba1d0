"""Which ELD a stage plays against: the behaviour-cloned simulator of a `fit-simulator` folder, or
the rule-based ELD; above both so that neither module imports the other."""

from __future__ import annotations

from pathlib import Path

from corpus_tools.core.config import Inventory
from corpus_tools.core.errors import InputError
from corpus_tools.simulator.usermodel import RuleUser, UserPolicy


def load_user(simulator: Path | None, inventory: Inventory | None) -> tuple[UserPolicy, str]:
    """The behaviour-cloned simulator in `simulator` (checked to fit `inventory`; None: the one it
    was fit on), else the rule-based ELD; and its name."""
    if simulator is None:
        return RuleUser(inventory or Inventory()), "rule"
    if not simulator.is_dir():
        raise InputError(simulator, "simulator folder not found")
    try:
        from corpus_tools.simulator.bc_user import BCUser
    except ImportError as exc:
        raise InputError(simulator, f"the behaviour-cloned simulator is not available ({exc})") from None
    return BCUser.load(simulator, inventory), f"bc:{simulator.name}"
