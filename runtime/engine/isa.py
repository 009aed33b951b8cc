"""Which matrix kernels this CPU has: the instruction-set class that decides the fastest faithful engine.

Read from ``/proc/cpuinfo`` (Linux, x86 and ARM), which lists per processor the CPU's model and its feature
flags. The class is the best of, in order:

- ``amx``: x86 AMX tiles (flags ``amx_int8`` or ``amx_bf16``): int8 and bf16 matrix units (Sapphire Rapids and
  later). OpenVINO uses them; onnxruntime's CPU provider does not (docs/cpu_paths.md);
- ``vnni``: x86 int8 dot products (``avx512_vnni`` or ``avx_vnni``: Cascade Lake, Ice Lake, Alder Lake, Zen 4);
- ``avx512``: ``avx512f`` without VNNI (Skylake-SP);
- ``avx2``: ``avx2`` (Haswell and later, every Zen): int8 dot products only through the 16-bit
  ``vpmaddubsw`` pair sums;
- ``arm``: AArch64 / ARMv7 with NEON (``Features``: ``asimd`` or ``neon``); ``asimddp`` (int8 dot products,
  ``sdot``/``udot``) and ``i8mm`` (int8 matrix multiply, ``smmla``) are kept in the flags, because they decide
  how fast int8 runs there;
- ``generic``: anything else (no /proc/cpuinfo, another OS, an x86 CPU without AVX2): every engine still runs,
  the probe decides.

``bf16`` is native bf16 arithmetic (x86 ``avx512_bf16`` or ``amx_bf16``, ARM ``bf16``): without it OpenVINO's
bf16 hint runs in f32, so the runtime does not treat "openvino" (bf16) as a separate choice.

Everything here is a pure function of the text, so tests fake any CPU; ``host_cpu()`` reads this one.
"""
from __future__ import annotations

import os
import platform
import re
from dataclasses import dataclass
from pathlib import Path

CLASSES = ("amx", "vnni", "avx512", "avx2", "arm", "generic")  # best first
X86_FLAGS = ("avx2", "fma", "avx512f", "avx512_vnni", "avx_vnni", "avx512_bf16", "amx_tile", "amx_int8",
             "amx_bf16")
ARM_FLAGS = ("asimd", "neon", "asimddp", "i8mm", "bf16", "sve", "fphp", "asimdhp")
CPUINFO = Path("/proc/cpuinfo")


@dataclass(frozen=True)
class CpuInfo:
    """The CPU facts that decide the kernels: its model name, the relevant flags and their class."""

    model: str
    arch: str  # "x86" | "arm" | "" (unknown)
    flags: frozenset[str]
    cpus: int  # CPUs this process may run on

    @property
    def isa_class(self) -> str:
        f = self.flags
        if self.arch == "arm":
            return "arm" if f & {"asimd", "neon"} else "generic"
        if f & {"amx_int8", "amx_bf16"}:
            return "amx"
        if f & {"avx512_vnni", "avx_vnni"}:
            return "vnni"
        if "avx512f" in f:
            return "avx512"
        if "avx2" in f:
            return "avx2"
        return "generic"

    @property
    def bf16(self) -> bool:
        """Native bf16 arithmetic (see the module docstring)."""
        return bool(self.flags & ({"bf16"} if self.arch == "arm" else {"avx512_bf16", "amx_bf16"}))

    @property
    def int8_dot(self) -> bool:
        """Int8 dot-product instructions (x86 VNNI or AMX, ARM ``asimddp``/``i8mm``)."""
        return bool(self.flags & {"avx512_vnni", "avx_vnni", "amx_int8", "asimddp", "i8mm"})

    def describe(self) -> str:
        """e.g. ``AMD EPYC 7B13 (avx2, 2 CPUs)``."""
        extra = sorted(self.flags & {"avx512_bf16", "asimddp", "i8mm", "bf16"})
        tags = ", ".join([self.isa_class, *extra, f"{self.cpus} CPU{'s' if self.cpus != 1 else ''}"])
        return f"{self.model or 'unknown CPU'} ({tags})"

    def key(self) -> str:
        """What identifies this machine's speed for the probe cache: model, class, flags, CPU count."""
        return f"{self.model}|{self.isa_class}|{','.join(sorted(self.flags))}|{self.cpus}"


_ARM_PARTS = {  # "CPU part" of ARM Ltd (implementer 0x41) cores, for a readable model name where none is given
    "0xd03": "Cortex-A53", "0xd04": "Cortex-A35", "0xd05": "Cortex-A55", "0xd07": "Cortex-A57",
    "0xd08": "Cortex-A72", "0xd09": "Cortex-A73", "0xd0a": "Cortex-A75", "0xd0b": "Cortex-A76",
    "0xd0c": "Neoverse-N1", "0xd0d": "Cortex-A77", "0xd40": "Neoverse-V1", "0xd41": "Cortex-A78",
    "0xd42": "Cortex-A78AE", "0xd44": "Cortex-X1", "0xd46": "Cortex-A510", "0xd47": "Cortex-A710",
    "0xd48": "Cortex-X2", "0xd49": "Neoverse-N2", "0xd4f": "Neoverse-V2",
}


def _field(text: str, name: str) -> str | None:
    m = re.search(rf"^{name}\s*:\s*(.*)$", text, re.M | re.I)
    return m.group(1).strip() if m else None


def parse_cpuinfo(text: str, machine: str | None = None, cpus: int | None = None) -> CpuInfo:
    """The ``CpuInfo`` of a ``/proc/cpuinfo`` text (the first processor's block is enough: Linux lists the same
    flags for every core of a homogeneous CPU; on big.LITTLE ARM the features are common to all cores).
    ``machine`` is ``platform.machine()`` (used when the text does not say which architecture it is)."""
    cpus = cpus if cpus is not None else len(os.sched_getaffinity(0))
    machine = (machine if machine is not None else platform.machine()).lower()
    x86_flags = _field(text, "flags")
    arm_features = _field(text, "Features")
    if x86_flags is not None and arm_features is None:
        arch, have = "x86", set(x86_flags.split()) & set(X86_FLAGS)
        model = _field(text, "model name") or ""
    elif arm_features is not None:
        arch, have = "arm", set(arm_features.split()) & set(ARM_FLAGS)
        model = _field(text, "model name") or _field(text, "Hardware") or _field(text, "Model") or ""
        part = (_field(text, "CPU part") or "").lower()
        if (not model or model.lower().startswith("arm")) and part in _ARM_PARTS \
                and (_field(text, "CPU implementer") or "").lower() == "0x41":
            model = f"ARM {_ARM_PARTS[part]}"
    else:  # no flags line: another OS or an emulator
        arch = "x86" if machine in ("x86_64", "amd64", "i686", "i386") else \
            "arm" if machine.startswith(("aarch64", "arm")) else ""
        have, model = set(), _field(text, "model name") or ""
        if arch == "arm" and machine.startswith("aarch64"):
            have = {"asimd"}  # AArch64 always has Advanced SIMD (NEON): an ARMv8-A requirement
    return CpuInfo(model=" ".join(model.split()), arch=arch, flags=frozenset(have), cpus=cpus)


def host_cpu(path: Path = CPUINFO) -> CpuInfo:
    """This machine's ``CpuInfo`` (an unreadable /proc/cpuinfo gives the ``generic`` or bare ``arm`` class)."""
    try:
        text = path.read_text(errors="replace")
    except OSError:
        text = ""
    info = parse_cpuinfo(text)
    if not info.model:
        info = CpuInfo(platform.processor() or platform.machine() or "", info.arch, info.flags, info.cpus)
    return info
