"""What an episode's last bits depend on besides the code: CPU kernels and simulator version.

A committed episode reproduces bit for bit only on the platform that ran it. Measured on the
same code (commit b6e0e99): the gym study's LP-MPPI and SMPPI episodes of an Intel AVX-512
machine differ on an AMD AVX2 machine (MKL's float32 GEMM kernels sum in another order: the
low-pass mixing and the weighted update change in the last bit, and chaotic MuJoCo dynamics
amplify that), and MuJoCo 4.1.0 changes HalfCheetah episodes of 4.0.1 even for white-noise MPPI.
So every evaluation episode records :func:`platform_key`, and reproduction checks compare it.
"""

from __future__ import annotations

import functools
import platform as _platform

__all__ = ["LEGACY_PLATFORM", "platform_key", "cpu_field"]

#: The platform of results committed before episodes recorded theirs (until 2026-12-14): an
#: Intel Xeon with AVX-512 (the machine line of the README's overhead tables of that time),
#: torch 2.13.0+cpu and MuJoCo 4.0.1 (4.1.0 changes those episodes; they reproduced in CI then).
LEGACY_PLATFORM = "GenuineIntel AVX512, torch 2.13.0+cpu, mujoco 4.0.1"


def cpu_field(name: str) -> str | None:
    """A field of the first CPU in ``/proc/cpuinfo`` (``"vendor_id"``, ``"model name"``), or
    None."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(name):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def _cpu_vendor() -> str:
    return cpu_field("vendor_id") or _platform.processor() or _platform.machine() or "unknown-cpu"


@functools.lru_cache(maxsize=1)
def platform_key() -> str:
    """``"<cpu vendor> <torch cpu capability>, torch <version>, mujoco <version>"`` of this process.

    The parts that decide the last bits of an episode (see the module docstring); two episodes
    with the same code, parameters, seed and key are equal bit for bit.
    """
    import torch

    try:
        import mujoco

        mj = mujoco.__version__
    except ImportError:
        mj = "none"
    return (
        f"{_cpu_vendor()} {torch.backends.cpu.get_cpu_capability()}, "
        f"torch {torch.__version__}, mujoco {mj}"
    )
