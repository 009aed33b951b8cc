"""python -m bench.device_auto end to end on the trained demo model's family (its int8 file with a pass hand-set
for this CPU class, a 7-bit file with a fail): the table holds exactly the faithful pairs, and the line says
which one auto chose (structure only: which is fastest depends on the machine)."""
import shutil

from conftest import REPO


def test_device_auto_bench_reports_the_faithful_pairs_and_the_choice(tmp_path, capsys):
    from bench import device_auto
    from export.fidelity import record_verdict
    from export.quantize import quantize_int8
    from runtime.engine.isa import host_cpu

    fp32 = shutil.copyfile(REPO / "models" / "demo_tiny.onnx", tmp_path / "m.onnx")
    cls = host_cpu().isa_class
    record_verdict(quantize_int8(fp32, tmp_path / "m.int8.onnx"), f"cpu@{cls}", True)
    record_verdict(quantize_int8(fp32, tmp_path / "m.int8r.onnx", reduce_range=True), f"cpu@{cls}", False)
    assert device_auto.main(["--model", str(fp32), "--rounds", "1"]) == 0
    out = capsys.readouterr().out.splitlines()
    rows = [t.split()[0] + " " + t.split()[2] for t in out if t.startswith("  ")]
    assert "m.onnx cpu" in rows and "m.int8.onnx cpu" in rows and not any("int8r" in r for r in rows)
    last = out[-1]
    assert last.startswith("auto chose m.") and "the fastest faithful" in last
    assert "m.int8r.onnx on cpu (fidelity fail)" in last
    assert device_auto.main(["--model", str(tmp_path / "absent.onnx")]) == 1
