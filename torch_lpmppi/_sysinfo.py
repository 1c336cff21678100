"""Facts about the machine, for benchmark headers and result provenance (not public API)."""

from __future__ import annotations

__all__ = ["cpu_field"]


def cpu_field(name: str) -> str | None:
    """A field of the first CPU in ``/proc/cpuinfo`` (``"vendor_id"``, ``"model name"``), or None."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(name):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None
