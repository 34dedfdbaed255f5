"""reproducibility.json says which CPU and which kernels (issue 27 part 2): cpuinfo texts of
known CPUs parse to their vendor / family / model / microarchitecture / ISA level; the record a
training run writes is read back with numpy's SIMD dispatch, the OpenBLAS core type and torch's
capability, and a switched kernel set shows in its dispatch_key."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from platoonctl.train import common, machine

_V3 = "fpu sse sse2 ssse3 sse4_1 sse4_2 popcnt cx16 lahf_lm avx avx2 bmi1 bmi2 f16c fma abm movbe xsave"
_V4 = _V3 + " avx512f avx512bw avx512cd avx512dq avx512vl avx512_vnni avx512_bf16"


def _cpuinfo(vendor: str, family: int, model: int, stepping: int, name: str, flags: str) -> str:
    block = (f"processor\t: 0\nvendor_id\t: {vendor}\ncpu family\t: {family}\nmodel\t\t: {model}\n"
             f"model name\t: {name}\nstepping\t: {stepping}\nmicrocode\t: 0x1\nflags\t\t: {flags}\n")
    return block + "\n" + block.replace("processor\t: 0", "processor\t: 1")


@pytest.mark.parametrize(("text", "want"), [
    (_cpuinfo("AuthenticAMD", 25, 1, 1, "AMD EPYC", _V3),
     {"vendor": "AuthenticAMD", "family": 25, "model": 1, "stepping": 1,
      "microarchitecture": "Zen 3", "isa_level": "x86-64-v3", "avx512": []}),
    (_cpuinfo("AuthenticAMD", 25, 17, 1, "AMD EPYC 9R14", _V4),
     {"family": 25, "model": 17, "microarchitecture": "Zen 4", "isa_level": "x86-64-v4"}),
    (_cpuinfo("GenuineIntel", 6, 85, 7, "Intel(R) Xeon(R) Platinum 8259CL", _V4),
     {"vendor": "GenuineIntel", "microarchitecture": "Skylake-SP/Cascade Lake",
      "isa_level": "x86-64-v4", "model_name": "Intel(R) Xeon(R) Platinum 8259CL"}),
    (_cpuinfo("GenuineIntel", 6, 250, 0, "Future", "sse sse2"),
     {"microarchitecture": "unknown", "isa_level": "x86-64"}),
    ("processor\t: 0\nCPU implementer\t: 0x41\nCPU part\t: 0xd0c\nFeatures\t: fp asimd\n",
     {"vendor": "0x41", "family": None, "isa_level": None, "microarchitecture": "unknown"}),
    ("", {"vendor": None, "model_name": None, "family": None}),
])
def test_cpuinfo_gives_the_cpu_type(text, want):
    got = machine.describe_cpu(text)
    assert {k: got[k] for k in want} == want
    if "avx512f" in text:
        assert "avx512_vnni" in got["avx512"] and got["avx512"] == sorted(got["avx512"])


def test_the_training_record_is_written_and_read_back(tmp_path):
    pytest.importorskip("torch")
    rec = common.start_record(tmp_path, threads=1)
    back = common.run_record(tmp_path)
    assert back == json.loads(json.dumps(rec)) and back["record_version"] == 2
    here = machine.describe_cpu(open("/proc/cpuinfo").read()) if os.path.exists(
        "/proc/cpuinfo") else None
    if here is not None:
        assert back["cpu_type"]["family"] == here["family"]
        assert back["cpu_type"]["model"] == here["model"]
    simd = machine.numpy_dispatch()
    assert back["numpy_simd"] == simd and back["dispatch_key"]["numpy_simd"] == simd["found"]
    import torch

    assert back["dispatch_key"]["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    if machine.blas_libraries() is not None:  # threadpoolctl (the [train] extra) installed
        assert any(lib["internal_api"] == "openblas" for lib in back["blas"])
        assert back["openblas_coretype"] == back["dispatch_key"]["openblas_coretype"]
    else:
        assert back["blas"].startswith("unknown") and back["openblas_coretype"] is None
    # kept through a resume: a second start reads the first record, it does not retake it
    assert common.start_record(tmp_path, threads=4) == back


def _key_under(env: dict[str, str]) -> dict:
    code = ("import json; from platoonctl.train import common; "
            "print(json.dumps(common.reproducibility_record(1)))")
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, **env},
                         capture_output=True, text=True, check=True).stdout
    return json.loads(out)


@pytest.mark.slow
def test_a_switched_kernel_set_shows_in_the_dispatch_key():
    pytest.importorskip("torch")
    pytest.importorskip("threadpoolctl")
    base = _key_under({})
    if base["numpy_simd"]["found"]:
        off = _key_under({"NPY_DISABLE_CPU_FEATURES": " ".join(base["numpy_simd"]["found"])})
        assert off["dispatch_key"]["numpy_simd"] == []
        assert off["dispatch_env"]["NPY_DISABLE_CPU_FEATURES"]
    core = base["openblas_coretype"]
    other = "Nehalem" if core and core.lower() == "sandybridge" else "SandyBridge"
    blas = _key_under({"OPENBLAS_CORETYPE": other})
    assert blas["dispatch_key"]["openblas_coretype"].lower() == other.lower()
    aten = _key_under({"ATEN_CPU_CAPABILITY": "default"})
    assert aten["dispatch_key"]["torch_cpu_capability"] == "DEFAULT"
    assert aten["dispatch_key"]["cpu"] == base["dispatch_key"]["cpu"]
