"""Pin every library that picks its code by CPU at run time to one instruction-set level: AVX2.

NumPy, OpenCV (its dispatched kernels and IPP), torch (ATen, oneDNN, MKL), OpenVINO, Arrow and
OpenBLAS each choose SSE, AVX2 or AVX-512 code when they load, and the paths round differently:
on an AVX-512 CPU the sample, every feature table and the metrics came out other bytes than on
an AVX2-only one. Each library reads an environment switch once, when it loads, so the switches
are set here, in the package's first module (`stages/__init__.py` imports it before anything
else): `python -m stages...`, `reachcast`, the commands in dvc.yaml, pool workers (they inherit
the environment) and Ray workers (`ray_env()` goes into their runtime_env) all pass through it.

A switch the user has already set is left as it is, and `OPENBLAS_CORETYPE` is only set where
the machine has not set it. `REACHCAST_PORTABLE=0` turns the pins off (to measure their cost, or
to compare a run against a capped one). `loaded_levels()` says what each loaded library actually
dispatches, so a test or a report can check that the pins took effect.

This module imports nothing but the standard library: it must run before NumPy loads.
"""

from __future__ import annotations

import os
import sys
import warnings

LEVEL = "AVX2"  # x86-64-v3: AVX2, FMA3, BMI2; every x86-64 CPU sold since about 2015 has it

# NumPy's dispatch targets above X86_V3 (numpy._core._multiarray_umath.__cpu_dispatch__ of
# NumPy 2.4); one the CPU does not have is ignored.
_NUMPY_ABOVE = ("X86_V4", "AVX512_ICL", "AVX512_SPR")
# OpenCV's dispatch targets above AVX2 (cv2.getCPUFeaturesLine()); AVX_VNNI is the VEX
# encoding some AVX2 CPUs have and others lack, so it goes too.
_OPENCV_ABOVE = ("AVX_VNNI", "AVX512F", "AVX512-SKX", "AVX512-CLX", "AVX512-CNL", "AVX512-ICL")

PINS: dict[str, str] = {
    "NPY_DISABLE_CPU_FEATURES": " ".join(_NUMPY_ABOVE),
    "OPENCV_CPU_DISABLE": ",".join(_OPENCV_ABOVE),
    "OPENCV_IPP": "avx2",  # IPP inside OpenCV: its AVX2 (l9) code, not AVX-512 (k0)
    "ATEN_CPU_CAPABILITY": "avx2",  # torch's own vectorised kernels
    "ONEDNN_MAX_CPU_ISA": LEVEL,  # oneDNN, in torch and in OpenVINO
    "DNNL_MAX_CPU_ISA": LEVEL,  # the same switch under oneDNN's older name
    "OV_CPU_MAX_ISA": LEVEL,  # OpenVINO's own CPU kernels (set together with oneDNN's)
    "MKL_CBWR": "AVX2,STRICT",  # MKL's conditional numerical reproducibility, at AVX2
    "MKL_ENABLE_INSTRUCTIONS": LEVEL,
    "ARROW_USER_SIMD_LEVEL": LEVEL,  # Arrow's compute and Parquet kernels
}
# OpenBLAS (NumPy's and SciPy's BLAS): a core type of the AVX2 class, unless the machine set one
OPENBLAS_DEFAULT = "Haswell"
SWITCH = "REACHCAST_PORTABLE"
_WATCHED = ("numpy", "cv2", "torch", "pyarrow", "openvino")
_ADDED: list[str] = []  # the variables apply() set, so machine_env() can take them out again


def enabled(env: dict[str, str] | os._Environ[str] | None = None) -> bool:
    """Return whether the pins are on (they are unless REACHCAST_PORTABLE is 0, off or false)."""
    value = (os.environ if env is None else env).get(SWITCH, "1").strip().lower()
    return value not in ("0", "off", "false", "no")


def pin_env() -> dict[str, str]:
    """Return every variable the pins set, OpenBLAS's default core type included."""
    return {**PINS, "OPENBLAS_CORETYPE": OPENBLAS_DEFAULT}


def apply() -> list[str]:
    """Set the pins in os.environ (keeping values already set); return libraries loaded too early.

    A library imported before this ran has already chosen its code: it is named in a warning.
    """
    if not enabled():
        return []
    for key, value in pin_env().items():
        if key not in os.environ:
            os.environ[key] = value
            _ADDED.append(key)
    early = [m for m in _WATCHED if m in sys.modules]
    if early:
        warnings.warn(f"reachcast: {', '.join(early)} loaded before the CPU pins were set; their "
                      "results may depend on this CPU (import stages first)", stacklevel=2)
    return early


def machine_env() -> dict[str, str]:
    """Return os.environ as it was before apply() added the pins (for a child run unpinned)."""
    return {k: v for k, v in os.environ.items() if k not in _ADDED}


def ray_env() -> dict[str, str]:
    """Return the variables a Ray worker needs to run as pinned as this process (runtime_env)."""
    keys = [SWITCH, *pin_env()]
    return {k: os.environ[k] for k in keys if k in os.environ}


def loaded_levels() -> dict[str, str]:
    """Return the highest instruction set each loaded library dispatches to, by library name.

    Only libraries already imported are asked (asking would import them). Values are "AVX2",
    "AVX512" or another level name the library reports.
    """
    out: dict[str, str] = {}
    if "numpy" in sys.modules:
        from numpy._core import _multiarray_umath as umath  # type: ignore[attr-defined]

        feats = umath.__cpu_features__
        out["numpy"] = "AVX512" if any(feats.get(f) for f in _NUMPY_ABOVE) else (
            "AVX2" if feats.get("X86_V3") else "below AVX2")
    if "cv2" in sys.modules:
        cv2 = sys.modules["cv2"]
        # "*NAME": a dispatched feature this CPU runs; "*NAME?": one it lacks or has switched off
        line = cv2.getCPUFeaturesLine().split()
        on = {t.lstrip("*") for t in line if not t.endswith("?")}
        out["opencv"] = "AVX512" if on & set(_OPENCV_ABOVE) else ("AVX2" if "AVX2" in on else
                                                                 "below AVX2")
        ipp = cv2.ipp.getIppVersion() if cv2.ipp.useIPP() else "off"
        out["opencv_ipp"] = "AVX512" if "AVX-512" in ipp else ("AVX2" if "AVX2" in ipp else ipp)
    if "torch" in sys.modules:
        out["torch"] = str(sys.modules["torch"].backends.cpu.get_cpu_capability())
    if "pyarrow" in sys.modules:
        out["arrow"] = str(sys.modules["pyarrow"].runtime_info().simd_level).upper()
    return out
