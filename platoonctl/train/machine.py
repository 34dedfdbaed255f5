"""The machine facts that decide a float result's last bits (issue 27): the CPU (vendor, model,
family/model/stepping, microarchitecture, vector ISA), numpy's SIMD dispatch, the BLAS core type
and torch's ATen kernel set.  Training writes them into ``reproducibility.json``: a retrain gives
the same bytes only where all of them match (docs/training.md §7.1).

``describe_cpu`` and ``isa_level`` are pure (text in, dict out; tested on recorded cpuinfo
texts); ``machine_record`` reads the running process.
"""

from __future__ import annotations

import os
import platform
from pathlib import Path
from typing import Any

#: environment variables that switch a kernel set without changing the code
DISPATCH_ENV = ("NPY_DISABLE_CPU_FEATURES", "NPY_ENABLE_CPU_FEATURES", "OPENBLAS_CORETYPE",
                "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_ENABLE_INSTRUCTIONS",
                "MKL_CBWR", "ATEN_CPU_CAPABILITY")

# (vendor_id, cpu family) -> [(first model, last model, name)]: the x86 cores whose kernels
# (AVX2 / AVX-512 paths, FMA latency) the libraries here choose between; others are "unknown"
# and the family/model/stepping numbers still say exactly which CPU it was
_MICROARCH: dict[tuple[str, int], list[tuple[int, int, str]]] = {
    ("AuthenticAMD", 0x17): [(0x00, 0x2F, "Zen/Zen+"), (0x30, 0xFF, "Zen 2")],
    ("AuthenticAMD", 0x19): [(0x00, 0x0F, "Zen 3"), (0x10, 0x1F, "Zen 4"),
                             (0x20, 0x5F, "Zen 3"), (0x60, 0xAF, "Zen 4")],
    ("AuthenticAMD", 0x1A): [(0x00, 0xFF, "Zen 5")],
    ("GenuineIntel", 6): [(0x3C, 0x3C, "Haswell"), (0x3F, 0x3F, "Haswell"),
                          (0x45, 0x46, "Haswell"), (0x3D, 0x3D, "Broadwell"),
                          (0x47, 0x47, "Broadwell"), (0x4F, 0x4F, "Broadwell"),
                          (0x56, 0x56, "Broadwell"), (0x4E, 0x4E, "Skylake"),
                          (0x5E, 0x5E, "Skylake"), (0x55, 0x55, "Skylake-SP/Cascade Lake"),
                          (0x6A, 0x6C, "Ice Lake-SP"), (0x7D, 0x7E, "Ice Lake"),
                          (0x8C, 0x8D, "Tiger Lake"), (0x8F, 0x8F, "Sapphire Rapids"),
                          (0xCF, 0xCF, "Emerald Rapids"), (0xAD, 0xAE, "Granite Rapids"),
                          (0x97, 0x9A, "Alder Lake"), (0xB7, 0xB7, "Raptor Lake"),
                          (0xBA, 0xBF, "Raptor Lake")],
}

# x86-64 micro-architecture levels (the psABI's), by the cpuinfo flags each one adds
_LEVELS: tuple[tuple[str, frozenset[str]], ...] = (
    ("x86-64-v2", frozenset({"cx16", "lahf_lm", "popcnt", "sse4_1", "sse4_2", "ssse3"})),
    ("x86-64-v3", frozenset({"avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe",
                             "xsave"})),
    ("x86-64-v4", frozenset({"avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl"})),
)


def isa_level(flags: set[str] | frozenset[str]) -> str:
    """The highest x86-64 level whose flags are all present ("x86-64" for the base)."""
    level = "x86-64"
    for name, need in _LEVELS:
        if not need <= flags:
            break
        level = name
    return level


def microarchitecture(vendor: str | None, family: int | None, model: int | None) -> str:
    for lo, hi, name in _MICROARCH.get((vendor or "", family if family is not None else -1), []):
        if model is not None and lo <= model <= hi:
            return name
    return "unknown"


def _int(value: str | None) -> int | None:
    try:
        return int(value, 0) if value is not None else None
    except ValueError:
        return None


def describe_cpu(cpuinfo: str) -> dict[str, Any]:
    """The first processor of a ``/proc/cpuinfo`` text: vendor, model name, family, model,
    stepping, microcode, microarchitecture, x86-64 level and AVX-512 subsets (None where the
    text does not say, e.g. on ARM, whose keys differ)."""
    fields: dict[str, str] = {}
    for line in cpuinfo.splitlines():
        if not line.strip():
            if fields:  # the first processor's block is enough: they are all the same CPU
                break
            continue
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    flags = frozenset(fields.get("flags", fields.get("Features", "")).split())
    vendor = fields.get("vendor_id") or fields.get("CPU implementer")
    family, model = _int(fields.get("cpu family")), _int(fields.get("model"))
    x86 = "vendor_id" in fields
    return {
        "vendor": vendor,
        "model_name": fields.get("model name") or fields.get("Processor"),
        "family": family,
        "model": model,
        "stepping": _int(fields.get("stepping")),
        "microcode": fields.get("microcode"),
        "microarchitecture": microarchitecture(vendor, family, model) if x86 else "unknown",
        "isa_level": isa_level(flags) if x86 else None,
        "avx512": sorted(f for f in flags if f.startswith("avx512")) if x86 else [],
    }


def numpy_dispatch() -> dict[str, Any]:
    """numpy's SIMD kernels of this process: compiled-in baseline, and of the dispatchable
    targets those the CPU (less NPY_DISABLE_CPU_FEATURES) lets it use."""
    try:
        from numpy._core import _multiarray_umath as mu  # numpy >= 2
    except ImportError:  # pragma: no cover - numpy 1.x
        from numpy.core import _multiarray_umath as mu  # type: ignore[no-redef]
    features = mu.__cpu_features__
    dispatch = list(mu.__cpu_dispatch__)
    return {
        "baseline": list(mu.__cpu_baseline__),
        "found": [f for f in dispatch if features.get(f)],
        "not_found": [f for f in dispatch if not features.get(f)],
    }


def blas_libraries() -> list[dict[str, Any]] | None:
    """The BLAS/OpenMP libraries loaded now, with version and core type (OpenBLAS's
    ``architecture``), via threadpoolctl; None when threadpoolctl is not installed."""
    try:
        import threadpoolctl
    except ImportError:
        return None
    import numpy  # noqa: F401  (loads numpy's OpenBLAS, so that it is listed)
    keep = ("user_api", "internal_api", "prefix", "version", "architecture", "threading_layer",
            "num_threads")
    return [{k: lib.get(k) for k in keep if k in lib} for lib in threadpoolctl.threadpool_info()]


def openblas_core(libs: list[dict[str, Any]] | None) -> str | None:
    for lib in libs or []:
        if lib.get("internal_api") == "openblas":
            return lib.get("architecture")
    return None


def _read_cpuinfo() -> str:
    try:
        return Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        return ""


def machine_record() -> dict[str, Any]:
    """Every fact above for this process (numpy's BLAS is loaded by importing numpy; torch's
    kernel set only if torch is importable)."""
    import numpy as np

    cpu = describe_cpu(_read_cpuinfo())
    if not cpu["model_name"]:
        cpu["model_name"] = platform.processor() or "unknown"
    libs = blas_libraries()
    rec: dict[str, Any] = {
        "machine": platform.machine(),
        "cpu": cpu,
        "numpy": np.__version__,
        "numpy_simd": numpy_dispatch(),
        "blas": libs if libs is not None else "unknown (threadpoolctl not installed)",
        "openblas_coretype": openblas_core(libs),
        "env": {k: os.environ[k] for k in DISPATCH_ENV if k in os.environ},
    }
    try:
        import torch
    except ImportError:
        rec["torch_cpu_capability"] = None
    else:
        rec["torch_cpu_capability"] = torch.backends.cpu.get_cpu_capability()
    return rec


def dispatch_key(rec: dict[str, Any]) -> dict[str, Any]:
    """What must match for a retrain to give the same bytes: CPU type and every kernel set
    (the part of a record two machines compare)."""
    cpu = rec.get("cpu") if isinstance(rec.get("cpu"), dict) else {}
    simd = rec.get("numpy_simd") if isinstance(rec.get("numpy_simd"), dict) else {}
    return {
        "cpu": [cpu.get("vendor"), cpu.get("family"), cpu.get("model"), cpu.get("stepping")],
        "numpy_simd": simd.get("found"),
        "openblas_coretype": rec.get("openblas_coretype"),
        "torch_cpu_capability": rec.get("torch_cpu_capability"),
    }
