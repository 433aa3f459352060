"""One command source at a time: the plant's force input is claimed, as ros2_control claims a command interface
(docs/reliability.md, "One command source"). Against mistakes, not attackers: an identity is what the sender writes.
"""

from __future__ import annotations

from typing import Callable

__all__ = ["ExclusiveSource", "source_node"]


def source_node(source: str) -> str:
    """The node name in a source identity ``<fully qualified node name>#<token>`` (``""``: unnamed)."""
    return source.split("#", 1)[0]


class ExclusiveSource:
    """Who owns the force input, and the commands refused from anyone else.

    The owner goes away after ``release_after_ns`` [ns] of silence, or when ``owner_present(node)``
    (None: silence only) says its node no longer publishes, checked on another source's command at
    most once per ``recheck_ns`` [ns]; the next source to send then takes over.
    """

    def __init__(self, release_after_ns: int, owner_present: Callable[[str], bool] | None = None,
                 recheck_ns: int = 100_000_000):
        if release_after_ns <= 0:
            raise ValueError(f"release_after_ns must be > 0, got {release_after_ns}")
        if recheck_ns < 0:
            raise ValueError(f"recheck_ns must be >= 0, got {recheck_ns}")
        self.release_after_ns = int(release_after_ns)
        self.recheck_ns = int(recheck_ns)
        self._owner_present = owner_present
        self.owner: str | None = None
        self._last_ns = 0  # the owner's newest command [ns, monotonic]
        self._checked_ns: int | None = None
        self.refused: dict[str, int] = {}  # source -> commands refused
        self.takeovers = 0  # times a source took over from an owner that had gone away

    @property
    def refused_total(self) -> int:
        """Commands refused from sources other than the owner."""
        return sum(self.refused.values())

    def admit(self, source: str, now_ns: int) -> bool:
        """True if the command of ``source`` at monotonic ``now_ns`` may drive the plant."""
        if source == self.owner:
            self._last_ns = now_ns
            return True
        if self.owner is not None and not self._gone(now_ns):
            self.refused[source] = self.refused.get(source, 0) + 1
            return False
        if self.owner is not None:
            self.takeovers += 1
        self.owner, self._last_ns, self._checked_ns = source, now_ns, None
        return True

    def first_refusal(self, source: str) -> bool:
        """True right after the first refused command of ``source`` (the moment to warn)."""
        return self.refused.get(source, 0) == 1

    def _gone(self, now_ns: int) -> bool:
        if now_ns - self._last_ns > self.release_after_ns:
            return True
        node = source_node(self.owner)
        if self._owner_present is None or not node:
            return False
        if self._checked_ns is not None and now_ns - self._checked_ns < self.recheck_ns:
            return False
        self._checked_ns = now_ns
        return not self._owner_present(node)

    def report(self) -> dict[str, str]:
        """Diagnostic values: the owner, the commands refused and from whom, takeovers."""
        return {"command_source": source_node(self.owner) or "unnamed" if self.owner is not None else "none",
                "refused_other_source": str(self.refused_total),
                "refused_sources": ", ".join(f"{source_node(s) or 'unnamed'}: {n}" for s, n in self.refused.items()),
                "source_takeovers": str(self.takeovers)}
