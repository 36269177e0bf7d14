"""What is said of the acknowledgers that fell short (entries of :meth:`.ledger.AckLedger.short`)."""

from __future__ import annotations

from typing import Any, Dict, Mapping, Optional

__all__ = ["describe", "short_error"]


def describe(name: str, gap: Mapping[str, Any]) -> str:
    """One log line for an entry of :meth:`.ledger.AckLedger.short`."""
    text = (f"{name} is short by {gap['short']} of {gap['expected']} samples" if gap["short"]
            else f"{name} processed every sample after all")
    text += f" (processed {gap['processed']}, acked up to sample {gap['acked']}"
    return text + (f"; dropped: {gap['dropped']})" if gap["dropped"] else ")")


def short_error(short: Mapping[str, Dict[str, Any]]) -> Optional[str]:
    """The one-line error for a run after which acknowledgers were short (None if none was):
    what the simulator and gyro_stack print before exiting :data:`gyro_sim.sim_cli.EXIT_SHORT`.
    One that was dropped but caught up from its queue is in the report, not in the error."""
    short = {name: gap for name, gap in short.items() if gap["short"]}
    if not short:
        return None
    return "acknowledging subscribers short: " + ", ".join(
        f"{name} ({gap['short']} of {gap['expected']} samples)" for name, gap in short.items())
