"""Where a result was made: the CPU and the numerical libraries that decide its last bits.

Contact-rich episodes are path-dependent, so a result is bit-identical only on the same CPU model with the
same MuJoCo, numpy and torch; on another CPU single episodes can end differently (README, Reproducibility).
Every evaluation JSON, run folder and study ``results.json`` records ``machine_info()``.
"""

from __future__ import annotations

import functools
import os
import platform
import sys
from importlib import metadata
from typing import Any

#: The fields that must agree for two results to be comparable bit for bit. ``cpu_features``: the SIMD
#: extensions numpy dispatches its kernels on (sin, cos, exp, ... differ in the last bit between them), since a
#: virtual machine's CPU model string ("AMD EPYC") can hide different generations.
NUMERICS_KEYS = ("cpu", "cpu_features", "mujoco", "numpy", "torch")


def _cpu_model() -> str:
    """The CPU's model name (Linux ``/proc/cpuinfo``, macOS ``sysctl``), else what ``platform`` says."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith(("model name", "Processor", "Hardware")):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    if sys.platform == "darwin":
        import subprocess

        try:
            out = subprocess.run(
                ["sysctl", "-n", "machdep.cpu.brand_string"], capture_output=True, text=True, timeout=5
            ).stdout.strip()
            if out:
                return out
        except (OSError, subprocess.SubprocessError):
            pass
    return platform.processor() or platform.machine() or "unknown"


def _version(module: str) -> str:
    """A library's version: the imported module's own (what actually runs), else the installed one's."""
    mod = sys.modules.get(module)
    if mod is not None and getattr(mod, "__version__", None):
        return str(mod.__version__)
    try:
        return metadata.version(module)
    except metadata.PackageNotFoundError:
        return "not installed"


def _cpu_features() -> str:
    """The CPU's SIMD extensions as numpy detects them (what its runtime dispatch chooses from)."""
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:  # numpy < 2
        try:
            from numpy.core._multiarray_umath import __cpu_features__ as features
        except ImportError:
            return "unknown"
    return " ".join(sorted(name for name, present in features.items() if present)) or "none"


@functools.cache
def _static_info() -> dict[str, Any]:
    return {
        "cpu": _cpu_model(),
        "cpu_features": _cpu_features(),
        "platform": platform.platform(),
        "python": platform.python_version(),
    }


def machine_info() -> dict[str, Any]:
    """CPU model, core counts, platform and the versions of MuJoCo, numpy, torch and jedp, as JSON-ready data."""
    import mujoco
    import numpy

    import jedp

    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        usable = os.cpu_count() or 1
    return {
        **_static_info(),
        "cores": os.cpu_count() or 1,
        "usable_cores": usable,
        "mujoco": mujoco.__version__,
        "numpy": numpy.__version__,
        "torch": _version("torch"),
        "jedp": jedp.__version__,
    }


def machine_line(info: dict[str, Any] | None) -> str:
    """One line for a report or ``jedp status``: ``AMD EPYC, 2 cores; MuJoCo 4.2.0, numpy …, torch …``."""
    if not info:
        return "not recorded (made before jedp recorded machines)"
    cores = info.get("cores", "?")
    return (
        f"{info.get('cpu', '?')}, {cores} core{'s' if cores != 1 else ''}; MuJoCo {info.get('mujoco', '?')}, "
        f"numpy {info.get('numpy', '?')}, torch {info.get('torch', '?')}"
    )


def numerics_key(info: dict[str, Any]) -> dict[str, Any]:
    """The part of a machine record that decides a result's last bits (``NUMERICS_KEYS``)."""
    return {k: info.get(k) for k in NUMERICS_KEYS}


def numerics_differ(a: dict[str, Any] | None, b: dict[str, Any] | None) -> list[str]:
    """The ``NUMERICS_KEYS`` on which two machine records differ (all of them if either is missing)."""
    if not a or not b:
        return list(NUMERICS_KEYS)
    return [k for k in NUMERICS_KEYS if a.get(k) != b.get(k)]


def tally_machines(records: list[dict[str, Any] | None]) -> list[dict[str, Any]]:
    """Distinct machines among results' ``machine`` records, with how many results each made (most first);
    results made before machines were recorded count as one ``None`` entry."""
    seen: dict[tuple, dict[str, Any]] = {}
    for rec in records:
        key = (*numerics_key(rec or {}).values(), (rec or {}).get("cores"))
        entry = seen.setdefault(key, {"machine": rec or None, "results": 0})
        entry["results"] += 1
    return sorted(seen.values(), key=lambda e: -e["results"])


def tally_text(tally: list[dict[str, Any]]) -> str:
    """``tally_machines`` as one sentence for a report or ``jedp status``."""
    if not tally:
        return "no evaluation yet"
    parts = [f"{machine_line(e['machine'])} ({e['results']} result{'s' if e['results'] != 1 else ''})" for e in tally]
    mixed = " Results from different CPUs or versions are not bit-identical." if len(tally) > 1 else ""
    return "; ".join(parts) + "." + mixed
