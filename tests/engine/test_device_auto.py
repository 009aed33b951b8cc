"""--device auto: ISA classes from faked /proc/cpuinfo, candidates and their fidelity gate, the choice on a fake
probe table, the probe cache, the one-line message, and the whole path on a tiny hand-built model.

Every expectation is written by hand from the rules in runtime/engine/auto.py's docstring (docs/cpu_paths.md); the
metadata reader is checked against the onnx library's own parse.
"""
from __future__ import annotations

import os
import time

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from runtime.contract import FIDELITY, build_meta, format_fidelity, parse_fidelity
from runtime.engine import auto
from runtime.engine.auto import Candidate, ProbeCache, candidates, choose, describe, eligibility, family, read_metadata
from runtime.engine.isa import CpuInfo, parse_cpuinfo

ZEN3 = """processor\t: 0
vendor_id\t: AuthenticAMD
model name\t: AMD EPYC 7B13
flags\t\t: fpu vme de pse tsc msr pae mce cx8 apic sep mtrr sse sse2 ht syscall nx mmxext fxsr_opt pdpe1gb rdtscp lm \
pni pclmulqdq ssse3 fma cx16 sse4_1 sse4_2 x2apic movbe popcnt aes xsave avx f16c rdrand hypervisor lahf_lm \
cmp_legacy cr8_legacy abm sse4a misalignsse 3dnowprefetch osvw topoext invpcid_single ssbd ibrs ibpb stibp vmmcall \
fsgsbase bmi1 avx2 smep bmi2 erms invpcid rdseed adx smap clflushopt clwb sha_ni xsaveopt xsavec xgetbv1 xsaves \
clzero xsaveerptr rdpru wbnoinvd arat npt nrip_save umip vaes vpclmulqdq rdpid fsrm
"""
SKYLAKE_SP = ("model name\t: Intel(R) Xeon(R) Gold 6148 CPU @ 2.40GHz\n"
              "flags\t\t: fpu sse sse2 avx avx2 fma avx512f avx512dq avx512cd avx512bw avx512vl\n")
CASCADE_LAKE = ("model name\t: Intel(R) Xeon(R) Platinum 8259CL CPU @ 2.50GHz\n"
                "flags\t\t: fpu sse sse2 avx avx2 fma avx512f avx512dq avx512cd avx512bw avx512vl avx512_vnni\n")
ALDER_LAKE = "model name\t: 12th Gen Intel(R) Core(TM) i7-1265U\nflags\t\t: fpu sse sse2 avx avx2 fma avx_vnni\n"
ZEN4 = ("model name\t: AMD EPYC 9R14\n"
        "flags\t\t: fpu avx avx2 fma avx512f avx512bw avx512vl avx512_bf16 avx512_vnni avx512_bitalg\n")
SAPPHIRE_RAPIDS = ("model name\t: Intel(R) Xeon(R) Platinum 8488C\n"
                   "flags\t\t: fpu avx avx2 fma avx512f avx512_vnni avx512_bf16 avx_vnni amx_bf16 avx512_fp16 "
                   "amx_tile amx_int8\n")
GRAVITON2 = """processor\t: 0
BogoMIPS\t: 243.75
Features\t: fp asimd evtstrm aes pmull sha1 sha2 crc32 atomics fphp asimdhp cpuid asimdrdm lrcpc dcpop asimddp ssbs
CPU implementer\t: 0x41
CPU architecture: 8
CPU variant\t: 0x3
CPU part\t: 0xd0c
CPU revision\t: 1
"""
PI3_ARMV7 = ("processor\t: 0\nmodel name\t: ARMv7 Processor rev 4 (v7l)\n"
             "Features\t: half thumb fastmult vfp edsp neon vfpv3 tls vfpv4 idiva idivt vfpd32 lpae evtstrm crc32\n"
             "CPU implementer\t: 0x41\nCPU part\t: 0xd03\n")
OLD_X86 = "model name\t: Intel(R) Atom(TM) CPU N270\nflags\t\t: fpu sse sse2 ssse3\n"


@pytest.mark.parametrize("text, machine, cls, bf16, model", [
    (ZEN3, "x86_64", "avx2", False, "AMD EPYC 7B13"),
    (SKYLAKE_SP, "x86_64", "avx512", False, "Intel(R) Xeon(R) Gold 6148 CPU @ 2.40GHz"),
    (CASCADE_LAKE, "x86_64", "vnni", False, "Intel(R) Xeon(R) Platinum 8259CL CPU @ 2.50GHz"),
    (ALDER_LAKE, "x86_64", "vnni", False, "12th Gen Intel(R) Core(TM) i7-1265U"),
    (ZEN4, "x86_64", "vnni", True, "AMD EPYC 9R14"),
    (SAPPHIRE_RAPIDS, "x86_64", "amx", True, "Intel(R) Xeon(R) Platinum 8488C"),
    (GRAVITON2, "aarch64", "arm", False, "ARM Neoverse-N1"),
    (PI3_ARMV7, "armv7l", "arm", False, "ARM Cortex-A53"),
    ("", "aarch64", "arm", False, ""),  # no /proc/cpuinfo text: AArch64 always has NEON
    (OLD_X86, "i686", "generic", False, "Intel(R) Atom(TM) CPU N270"),
    ("", "riscv64", "generic", False, ""),
])
def test_isa_class_of_faked_cpuinfo(text, machine, cls, bf16, model):
    cpu = parse_cpuinfo(text, machine=machine, cpus=2)
    assert (cpu.isa_class, cpu.bf16, cpu.model) == (cls, bf16, model)


def test_isa_flags_that_matter_are_kept_and_describe_names_them():
    arm = parse_cpuinfo(GRAVITON2, machine="aarch64", cpus=4)
    assert arm.flags == {"asimd", "asimddp", "fphp", "asimdhp"} and arm.int8_dot
    assert arm.describe() == "ARM Neoverse-N1 (arm, asimddp, 4 CPUs)"
    zen3 = parse_cpuinfo(ZEN3, machine="x86_64", cpus=2)
    assert zen3.flags == {"avx2", "fma"} and not zen3.int8_dot
    assert zen3.describe() == "AMD EPYC 7B13 (avx2, 2 CPUs)"
    # the probe cache tells machines apart by model, flags and CPU count
    assert zen3.key() != parse_cpuinfo(ZEN3, machine="x86_64", cpus=1).key()


# --- metadata and the fidelity gate -----------------------------------------------------------------------
def tiny_hoe_model(path, precision="fp32", fidelity=None, weights="sha256:" + "ab" * 32, quantization="",
                   seed=0, width=1):
    """A tiny Part-HOE-shaped graph: images [N,3,256,192] -> mean colour -> Gemm -> softmax (72 bins) and
    sigmoid (confidence). ``width`` repeats a MatMul chain to make a slower file of the same contract."""
    rng = np.random.default_rng(seed)
    inits = [numpy_helper.from_array(rng.standard_normal((3, 72)).astype(np.float32), "w_o"),
             numpy_helper.from_array(rng.standard_normal((3, 1)).astype(np.float32), "w_c"),
             numpy_helper.from_array(np.eye(3, dtype=np.float32), "eye")]
    nodes = [helper.make_node("GlobalAveragePool", ["images"], ["gap"]),
             helper.make_node("Flatten", ["gap"], ["f0"])]
    for i in range(width):
        nodes.append(helper.make_node("MatMul", [f"f{i}", "eye"], [f"f{i + 1}"]))
    nodes += [helper.make_node("MatMul", [f"f{width}", "w_o"], ["logits"]),
              helper.make_node("Softmax", ["logits"], ["orientation"], axis=1),
              helper.make_node("MatMul", [f"f{width}", "w_c"], ["c"]),
              helper.make_node("Sigmoid", ["c"], ["confidence"])]
    graph = helper.make_graph(
        nodes, "tiny", [helper.make_tensor_value_info("images", TensorProto.FLOAT, ["N", 3, 256, 192])],
        [helper.make_tensor_value_info("orientation", TensorProto.FLOAT, ["N", 72]),
         helper.make_tensor_value_info("confidence", TensorProto.FLOAT, ["N", 1])], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    meta = build_meta(weights, ["orientation", "confidence"], "tiny", precision=precision)
    if quantization:
        meta["quantization"] = quantization
    if fidelity is not None:
        meta[FIDELITY] = fidelity
    for k, v in meta.items():
        model.metadata_props.add(key=k, value=v)
    onnx.save(model, str(path))
    return path


def test_read_metadata_matches_onnx_and_survives_garbage(tmp_path):
    path = tiny_hoe_model(tmp_path / "m.onnx", fidelity="cpu=pass")
    want = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert read_metadata(path) == want and want[FIDELITY] == "cpu=pass"
    (tmp_path / "junk.onnx").write_bytes(b"\xff" * 64)
    (tmp_path / "empty.onnx").write_bytes(b"")
    assert read_metadata(tmp_path / "junk.onnx") == {} and read_metadata(tmp_path / "empty.onnx") == {}
    assert read_metadata(tmp_path / "missing.onnx") == {}


def test_fidelity_value_round_trip_and_malformed_pairs():
    assert format_fidelity({"openvino": "fail", "cpu": "pass"}) == "cpu=pass,openvino=fail"
    assert parse_fidelity("cpu=pass,openvino=fail") == {"cpu": "pass", "openvino": "fail"}
    assert parse_fidelity(None) == {} and parse_fidelity("") == {}
    assert parse_fidelity("cpu=maybe, =pass,openvino-f32=pass") == {"openvino-f32": "pass"}
    with pytest.raises(ValueError):
        format_fidelity({"cpu": "ok"})


@pytest.mark.parametrize("kind, device, verdicts, why", [
    ("fp32", "cpu", {}, None),  # the reference, on an exact engine
    ("fp32", "openvino-f32", {}, None),
    ("fp32", "cuda", {}, None),
    ("fp32", "openvino", {}, "no fidelity verdict"),  # bf16 arithmetic is a variant
    ("fp32", "openvino", {"openvino": "pass"}, None),
    ("int8", "cpu", {}, "no fidelity verdict"),
    ("int8", "cpu", {"cpu": "pass"}, None),
    ("int8", "cpu", {"cpu": "fail"}, "fidelity fail"),
    ("int8", "openvino-f32", {"cpu": "pass"}, "no fidelity verdict"),  # a pass counts for its own engine
    ("qdq", "openvino-f32", {"openvino": "pass"}, None),  # bf16 float layers passed: f32 ones are closer
    ("qdq", "openvino", {"openvino-f32": "pass"}, "no fidelity verdict"),  # ... not the other way round
    ("fp16", "cpu", {"cpu": "pass"}, "an fp16 file is for GPUs"),
    ("fp16", "cuda", {"cpu": "pass"}, None),
    ("fp16", "cuda", {}, "no fidelity pass"),
])
def test_eligibility_rules(kind, device, verdicts, why):
    assert eligibility(kind, device, verdicts) == why


def test_verdicts_hold_for_the_cpu_class_they_were_judged_on(tmp_path):
    v = {"cpu@amx": "pass", "cpu@avx2": "fail", "openvino-f32": "pass"}
    assert auto.verdicts_for(v, "amx") == {"cpu": "pass", "openvino-f32": "pass"}
    assert auto.verdicts_for(v, "avx2") == {"cpu": "fail", "openvino-f32": "pass"}
    assert auto.verdicts_for(v, "arm") == {"openvino-f32": "pass"}  # judged on neither class: no cpu verdict
    # a file judged faithful on an AMX host only is not a candidate on an AVX2 one
    fp32 = tiny_hoe_model(tmp_path / "m.onnx")
    tiny_hoe_model(tmp_path / "m.int8.onnx", "int8", "cpu@amx=pass", quantization="dynamic u8 activations")
    assert {c.path.name for c in candidates(fp32, ["cpu"], "amx")[0]} == {"m.onnx", "m.int8.onnx"}
    got, left = candidates(fp32, ["cpu"], "avx2")
    assert {c.path.name for c in got} == {"m.onnx"} and left == ["m.int8.onnx on cpu (no fidelity verdict)"]


def test_candidates_of_an_exported_family(tmp_path):
    fp32 = tiny_hoe_model(tmp_path / "m.onnx")
    tiny_hoe_model(tmp_path / "m.int8.onnx", "int8", "cpu=pass", quantization="dynamic u8 activations")
    tiny_hoe_model(tmp_path / "m.qdq.onnx", "int8", "cpu=fail,openvino=pass", quantization="static qdq s8")
    tiny_hoe_model(tmp_path / "m.fp16.onnx", "fp16", "cpu=pass")
    tiny_hoe_model(tmp_path / "m.old.onnx", "int8", "cpu=pass", weights="sha256:" + "cd" * 32,
                   quantization="dynamic u8 activations")
    tiny_hoe_model(tmp_path / "other.int8.onnx", "int8", "cpu=pass", quantization="dynamic")  # another family
    assert [p.name for p in family(fp32)] == ["m.onnx", "m.fp16.onnx", "m.int8.onnx", "m.old.onnx", "m.qdq.onnx"]
    # given a variant, the family is the same
    assert {p.name for p in family(tmp_path / "m.int8.onnx")} == {p.name for p in family(fp32)}
    got, left = candidates(fp32, ["cpu", "openvino-f32"])
    assert {(c.path.name, c.device, c.kind) for c in got} == {
        ("m.onnx", "cpu", "fp32"), ("m.onnx", "openvino-f32", "fp32"), ("m.int8.onnx", "cpu", "int8"),
        ("m.qdq.onnx", "openvino-f32", "qdq")}
    assert set(left) == {"m.int8.onnx on openvino-f32 (no fidelity verdict)", "m.old.onnx (another model's file)",
                         "m.qdq.onnx on cpu (fidelity fail)"}  # the fp16 file is not mentioned without a GPU
    got, left = candidates(fp32, ["cpu", "cuda"])
    assert ("m.fp16.onnx", "cuda") in {(c.path.name, c.device) for c in got}


# --- the choice and its message ---------------------------------------------------------------------------
def cand(name, device, kind, tmp_path):
    return Candidate(tmp_path / name, device, kind)


def test_choose_lowest_mean_frame_time_on_a_fake_probe_table(tmp_path):
    a = cand("m.onnx", "cpu", "fp32", tmp_path)
    b = cand("m.int8.onnx", "cpu", "int8", tmp_path)
    c = cand("m.qdq.onnx", "openvino-f32", "qdq", tmp_path)
    times = {a.key: {1: 90.0, 3: 250.0}, b.key: {1: 70.0, 3: 190.0}, c.key: {1: 66.0, 3: 198.0}}
    # mean frame time: a 170, b 130, c 132 -> b, although c is the faster one-person frame (no batch here is
    # slower than its single-crop calls, so none is run one crop at a time)
    assert choose([a, b, c], times, "avx2") is b
    times[c.key] = {1: 66.0, 3: 180.0}  # c 123 now
    assert choose([a, b, c], times, "avx2") is c
    # without probe times: the ISA class's measured table (avx2: int8 on cpu first; amx: static int8 on OpenVINO)
    assert choose([a, b, c], {}, "avx2") is b
    assert choose([a, b, c], {}, "amx") is c
    # a timed candidate always beats an untimed one
    assert choose([a, b, c], {a.key: {1: 500.0}}, "avx2") is a


def test_table_orders_are_fastest_first():
    assert auto.table_order("avx2")[0] == ("int8", "cpu")
    assert auto.table_order("amx")[0] == ("qdq", "openvino")
    assert auto.table_order("arm")[0] == ("int8", "cpu")
    for cls in ("amx", "avx2"):
        ms = [auto.SPEED[cls]["ms"][p] for p in auto.table_order(cls)]
        assert ms == sorted(ms)


def test_one_line_message(tmp_path):
    cpu = CpuInfo("AMD EPYC 7B13", "x86", frozenset({"avx2", "fma"}), 2)
    a = cand("m.onnx", "cpu", "fp32", tmp_path)
    b = cand("m.int8.onnx", "cpu", "int8", tmp_path)
    times = {a.key: {1: 90.0, 3: 240.0}, b.key: {1: 60.0, 3: 180.0}}
    line = describe(b, [a, b], times, ["m.qdq.onnx on cpu (no fidelity verdict)"], cpu, "probed now")
    assert "\n" not in line
    assert line == ("--device auto: m.int8.onnx on cpu (onnxruntime), 60.0 ms a crop at batch 1, 60.0 ms a crop at "
                    "batch 3: the fastest of 2 faithful candidates on AMD EPYC 7B13 (avx2, 2 CPUs) (probed now); "
                    "next m.onnx on cpu x1.38; left out: m.qdq.onnx on cpu (no fidelity verdict)")  # 165 / 120


# --- the probe, its cache, and the session it hands back ---------------------------------------------------
class SleepySession:
    """A Session whose calls take ``ms`` milliseconds (a stand-in for an engine of known speed)."""

    def __init__(self, path, device, ms):
        self.path, self.device, self.ms, self.calls = path, device, ms, 0

    def get_inputs(self):
        from runtime.types import IoInfo
        return [IoInfo("images", ["N", 3, 4, 4], "tensor(float)")]

    def prepare(self, batches):
        pass

    def run(self, names, feeds):
        self.calls += 1
        time.sleep(self.ms * len(feeds["images"]) / 1000.0)
        return []


def test_probe_is_cached_per_file_and_machine(tmp_path):
    fp32 = tiny_hoe_model(tmp_path / "m.onnx")
    int8 = tiny_hoe_model(tmp_path / "m.int8.onnx", "int8", "cpu=pass", quantization="dynamic u8 activations")
    speed = {("m.onnx", "cpu"): 12.0, ("m.int8.onnx", "cpu"): 2.0}
    opened = []

    def open_session(path, device):
        opened.append((path.name, device))
        return SleepySession(path, device, speed[path.name, device])

    cpu = parse_cpuinfo(ZEN3, machine="x86_64", cpus=2)
    kw = dict(cpu=cpu, have_openvino=False, have_cuda=False, probe=True, runs=1)
    first = auto.resolve(fp32, open_session, cache=ProbeCache(tmp_path / "cache"), **kw)
    assert (first.path, first.device) == (int8, "cpu") and sorted(opened) == sorted(speed)
    assert isinstance(first.session, SleepySession) and first.session.path == int8  # the probed one, reused
    assert "(probed now)" in first.line and first.line.startswith("--device auto: m.int8.onnx on cpu")
    assert (tmp_path / "cache" / auto.CACHE_FILE).is_file()
    opened.clear()
    again = auto.resolve(fp32, open_session, cache=ProbeCache(tmp_path / "cache"), **kw)
    assert opened == [] and again.session is None and (again.path, again.device) == (int8, "cpu")
    assert "(cached probe)" in again.line
    # a re-exported file (new mtime) is probed again, alone; another machine probes everything again
    st = int8.stat()
    os.utime(int8, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    line = auto.resolve(fp32, open_session, cache=ProbeCache(tmp_path / "cache"), **kw).line
    assert opened == [("m.int8.onnx", "cpu")] and "(1 probed now)" in line
    opened.clear()
    other = dict(kw, cpu=parse_cpuinfo(ZEN3, machine="x86_64", cpus=1))
    auto.resolve(fp32, open_session, cache=ProbeCache(tmp_path / "cache"), **other)
    assert sorted(opened) == sorted(speed)


def test_unwritable_cache_is_said_and_the_run_goes_on(tmp_path):
    fp32 = tiny_hoe_model(tmp_path / "m.onnx")
    tiny_hoe_model(tmp_path / "m.int8.onnx", "int8", "cpu=pass", quantization="dynamic u8 activations")
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    choice = auto.resolve(fp32, lambda p, d: SleepySession(p, d, 1.0 if "int8" in p.name else 5.0),
                          cpu=parse_cpuinfo(ZEN3, machine="x86_64", cpus=2), have_openvino=False, have_cuda=False,
                          cache=ProbeCache(blocker / "sub"), probe=True, runs=1)
    assert choice.path.name == "m.int8.onnx" and "not writable" in choice.line


def test_detector_is_probed_on_the_engines_the_hoe_choice_leaves(tmp_path):
    """One CPU engine's thread pool per process: an OpenVINO HOE leaves OpenVINO f32 to the detector, an
    onnxruntime HOE onnxruntime; a GPU HOE leaves every engine, and then the detector is probed."""
    det = tmp_path / "det.onnx"
    det.write_bytes(b"")  # not a Part-HOE file: no family
    spr = parse_cpuinfo(SAPPHIRE_RAPIDS, machine="x86_64", cpus=2)
    assert auto.engines_left("openvino", ["cpu", "openvino-f32", "openvino"]) == ["openvino-f32"]
    assert auto.engines_left("openvino-f32", ["cpu", "openvino-f32", "cuda"]) == ["openvino-f32", "cuda"]
    assert auto.engines_left("cpu", ["cpu", "openvino-f32", "openvino"]) == ["cpu"]
    assert auto.engines_left("cuda", ["cpu", "openvino-f32", "openvino", "cuda"]) == ["cpu", "openvino-f32",
                                                                                      "openvino", "cuda"]
    for hoe_device, want in (("openvino", "openvino-f32"), ("cpu", "cpu")):
        hoe = auto.AutoChoice(tmp_path / "m.onnx", hoe_device, f"--device auto: m.onnx on {hoe_device}")
        run = auto.AutoRun(hoe=hoe)
        choice = auto.resolve(det, lambda p, d: pytest.fail("one engine left: nothing to probe"), cpu=spr,
                              have_openvino=True, have_cuda=False, run=run)
        assert choice.device == want and run.detector is choice
        assert run.line().startswith(f"--device auto: HOE m.onnx on {hoe_device} | detector det.onnx on {want} ")
        assert f"the engines the HOE model's {hoe_device} leaves ({want})" in run.line()
    run = auto.AutoRun(hoe=auto.AutoChoice(tmp_path / "m.onnx", "cuda", "--device auto: m.onnx on cuda"))
    speed = {"cpu": 6.0, "openvino-f32": 2.0, "cuda": 4.0}
    choice = auto.resolve(det, lambda p, d: SleepySession(p, d, speed[d]), cpu=spr, have_openvino=True,
                          have_cuda=True, cache=ProbeCache(tmp_path / "c"), probe=True, runs=1, run=run)
    assert choice.device == "openvino-f32" and set(choice.times) == {f"det.onnx on {d}" for d in speed}
    assert auto.AutoRun().line() == "" and auto.AutoRun(detector=choice).line() == choice.line


def test_lone_variant_without_verdict_runs_as_given(tmp_path):
    int8 = tiny_hoe_model(tmp_path / "solo.int8.onnx", "int8", quantization="dynamic u8 activations")
    choice = auto.resolve(int8, lambda p, d: pytest.fail("nothing to probe"),
                          cpu=parse_cpuinfo(ZEN3, machine="x86_64", cpus=2), have_openvino=False, have_cuda=False)
    assert (choice.path, choice.device) == (int8, "cpu") and "no faithful candidate" in choice.line


def test_make_session_auto_end_to_end(tmp_path, monkeypatch, capsys):
    """The real engines on a tiny model: one line on stderr, a session of the chosen file that runs."""
    from runtime.engine.session import make_session

    monkeypatch.setenv("PARTHOE_CACHE_DIR", str(tmp_path / "cache"))
    fp32 = tiny_hoe_model(tmp_path / "m.onnx", width=1)
    slow = tiny_hoe_model(tmp_path / "m.int8.onnx", "int8", "cpu=fail", quantization="dynamic u8")
    sess = make_session(fp32, "auto")
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("--device auto: m.onnx on ")
    assert "m.int8.onnx on cpu (fidelity fail)" in err and sess.path == fp32
    out = sess.run(None, {"images": np.ones((2, 3, 256, 192), np.float32)})
    assert out[0].shape == (2, 72) and np.allclose(out[0].sum(1), 1.0, atol=1e-5)
    assert slow.is_file()


def test_cli_default_is_auto_unless_the_environment_says(monkeypatch):
    from runtime.cli import build_parser

    base = ["--video", "v.mp4", "--model", "m.onnx", "--boxes", "b.jsonl"]
    monkeypatch.delenv("PARTHOE_DEVICE", raising=False)
    assert build_parser().parse_args(base).device == "auto"
    monkeypatch.setenv("PARTHOE_DEVICE", "openvino")
    assert build_parser().parse_args(base).device == "openvino"


def test_crops_one_at_a_time_where_the_probe_says_so(tmp_path):
    from runtime.engine.session import ChunkedSession

    # hand-made: 3 crops in one call 390 ms, one crop 100 ms -> 3 calls 300 ms, 1.3x faster: chunk 1
    assert auto.chunk_for({1: 100.0, 3: 390.0}) == 1 and auto.effective({1: 100.0, 3: 390.0}) == {1: 100.0, 3: 300.0}
    assert auto.chunk_for({1: 100.0, 3: 310.0}) is None  # within CHUNK_MARGIN (5 %): batching kept
    assert auto.score({1: 100.0, 3: 390.0}) == 200.0 and auto.score({1: 100.0, 3: 250.0}) == 175.0
    # the wrapper runs crops in order and gives the batched call's results
    fp32 = tiny_hoe_model(tmp_path / "m.onnx")
    from runtime.engine.session import make_session

    inner = make_session(fp32, "cpu")
    x = np.random.default_rng(1).standard_normal((5, 3, 256, 192)).astype(np.float32)
    calls = []

    class Counting:
        path = fp32

        def run(self, names, feeds):
            calls.append(len(feeds["images"]))
            return inner.run(names, feeds)

    got = ChunkedSession(Counting(), 2).run(None, {"images": x})
    want = inner.run(None, {"images": x})
    assert calls == [2, 2, 1] and all(np.allclose(g, w, atol=1e-6) for g, w in zip(got, want))
    chosen = auto.resolve(fp32, lambda p, d: SleepySession(p, d, 1.0), cpu=parse_cpuinfo(ZEN3, "x86_64", 2),
                          have_openvino=False, have_cuda=False, cache=ProbeCache(tmp_path / "c"), probe=True)
    assert chosen.chunk is None  # one candidate: not probed, batching kept


def test_an_engine_that_fails_here_is_left_out_not_fatal(tmp_path):
    fp32 = tiny_hoe_model(tmp_path / "m.onnx")

    def open_session(path, device):
        if device == "openvino-f32":
            raise RuntimeError("Exception from src/inference: unsupported precision\nbf16 is not supported")
        return SleepySession(path, device, 1.0)

    choice = auto.resolve(fp32, open_session, cpu=parse_cpuinfo(GRAVITON2, "aarch64", 4), have_openvino=True,
                          have_cuda=False, cache=ProbeCache(tmp_path / "c"), probe=True, runs=1)
    assert (choice.path, choice.device) == (fp32, "cpu")
    assert "the fastest of 1 faithful candidate on" in choice.line
    assert "m.onnx on openvino-f32 (failed here: bf16 is not supported)" in choice.line
    # a bf16-capable ARM core gets no OpenVINO bf16 candidate (x86-only in OpenVINO's CPU plugin)
    assert auto.engines(CpuInfo("Neoverse-V1", "arm", frozenset({"asimd", "bf16"}), 4), True, False) == \
        ["cpu", "openvino-f32"]
    assert auto.engines(parse_cpuinfo(SAPPHIRE_RAPIDS, "x86_64", 2), True, True) == \
        ["cpu", "openvino-f32", "openvino", "cuda"]


def test_hoe_infer_says_both_choices_in_one_line(tmp_path, small_video):
    """hoe-infer under auto with a HOE family and a detector: one line on stderr names both choices."""
    import os
    import subprocess
    import sys

    from conftest import REPO
    from yolox_stub import build_yolox_stub

    fp32 = tiny_hoe_model(tmp_path / "m.onnx", width=1)
    det = build_yolox_stub(tmp_path / "det.onnx", 416, persons=[(100, 50, 180, 230, 0.9)], frame_hw=(240, 320))
    env = dict(os.environ, PARTHOE_DEVICE="auto", PARTHOE_CACHE_DIR=str(tmp_path / "cache"))
    proc = subprocess.run([sys.executable, "-m", "runtime.cli", "--video", str(small_video), "--model", str(fp32),
                           "--detector", str(det), "--output-json", str(tmp_path / "o.jsonl"), "--quiet"],
                          cwd=REPO, capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    lines = [t for t in proc.stderr.splitlines() if t.startswith("--device auto")]
    assert len(lines) == 1 and lines[0].startswith("--device auto: HOE m.onnx on ")
    assert " | detector det.onnx on cpu " in lines[0]


def test_finalists_are_timed_again_in_turns_so_a_load_burst_does_not_decide(tmp_path):
    """The int8 file runs at 2 ms a crop but a burst of foreign load slows its whole first-pass probe to 9 ms;
    the fp32 file runs at 4 ms. In turns, the int8 file's true speed shows and it is chosen."""
    fp32 = tiny_hoe_model(tmp_path / "m.onnx")
    tiny_hoe_model(tmp_path / "m.int8.onnx", "int8", "cpu=pass", quantization="dynamic u8 activations")

    class Burst(SleepySession):
        def run(self, names, feeds):
            self.ms = 9.0 if self.calls < 8 else 2.0  # the first pass: 2 batch sizes x (1 + 3 runs) calls
            return super().run(names, feeds)

    choice = auto.resolve(fp32, lambda p, d: Burst(p, d, 0) if "int8" in p.name else SleepySession(p, d, 4.0),
                          cpu=parse_cpuinfo(ZEN3, machine="x86_64", cpus=2), have_openvino=False, have_cuda=False,
                          cache=ProbeCache(tmp_path / "c"), probe=True)
    assert choice.path.name == "m.int8.onnx"
    assert choice.times["m.int8.onnx on cpu"][1] < 3.5 < 8.0 < choice.times["m.onnx on cpu"][3]
