"""hoe-batch on a real Ray cluster: a head and a worker node started here as two ``ray start`` processes with one
CPU each (shared by every test of the module), short generated videos and bags, hoe-batch run as its own process.

References are independent of hoe-batch: hoe-infer's own files on the same recordings (byte for byte), its
own error line for a bad recording, outputs read back by real readers (tests/output_readers.py), the model's
sha256 by hashlib, the process that holds a partial output open found in /proc.
"""
from __future__ import annotations

import hashlib
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from runtime.errors import EXIT_BROKEN, EXIT_OK

from conftest import REPO, SMALL_VIDEO_FRAMES, small_video_frame, write_video
from output_readers import bag_counts, json_frames, mcap_counts, video_frames

ray = pytest.importorskip("ray")  # the optional [batch] extra
sys.path.insert(0, str(REPO / "tests" / "ros"))  # the bag writer of the bag tests (rosbags' own writers)
rosbags = pytest.importorskip("rosbags.rosbag2")  # the optional [ros] extra
from test_bag_source import Bag, stamps_ns  # noqa: E402

RAY = str(Path(sys.executable).with_name("ray"))
BAG_FRAMES = 8
LONG_FRAMES = 120  # long enough to be killed mid-way on a loaded 2-core machine


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_node(args: list[str], log: Path) -> subprocess.Popen:
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    with open(log, "w") as f:  # the child keeps its own copy of the descriptor
        return subprocess.Popen([RAY, "start", "--block", "--num-cpus", "1", "--disable-usage-stats",
                                 "--node-ip-address", "127.0.0.1", *args], stdout=f, stderr=subprocess.STDOUT,
                                env=env, start_new_session=True)


NODES_UP = """
import sys, time, ray
ray.init(address=sys.argv[1], log_to_driver=False, logging_level="ERROR")
end = time.time() + 90
while time.time() < end and sum(n["Alive"] for n in ray.nodes()) < 2:
    time.sleep(0.5)
print(sum(n["Alive"] for n in ray.nodes()))
"""


@dataclass(frozen=True)
class Cluster:
    gcs: str  # HOST:PORT of the head's GCS
    client: str  # ray://HOST:PORT of the head's Ray client server


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A two-node Ray cluster (head + worker, 1 CPU each); both process groups are killed at the end. Ray's
    token (Ray 2.61 refuses a head without one) is this module's own, in RAY_AUTH_TOKEN for every process the
    tests start: nothing is written to ~/.ray."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("RAY_AUTH_TOKEN", secrets.token_hex(32))
        yield from _cluster(tmp_path_factory)


def _cluster(tmp_path_factory):
    logs = tmp_path_factory.mktemp("ray_logs")
    port, client_port = free_port(), free_port()
    nodes = [start_node(["--head", "--port", str(port), "--include-dashboard", "false", "--ray-client-server-port",
                         str(client_port)], logs / "head.log")]
    address = f"127.0.0.1:{port}"
    try:
        nodes.append(start_node(["--address", address], logs / "worker.log"))
        up = subprocess.run([sys.executable, "-c", NODES_UP, address], capture_output=True, text=True, timeout=150)
        assert up.stdout.strip() == "2", (up.stdout, up.stderr[-2000:], (logs / "head.log").read_text()[-2000:])
        yield Cluster(address, f"ray://127.0.0.1:{client_port}")
    finally:
        for p in nodes:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=30)


def hoe_batch(*args, address: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "runtime.batch.cli", *map(str, args), "--address", address],
                          cwd=REPO, capture_output=True, text=True, timeout=timeout)


def hoe_infer(tmp: Path, kind: str, source: Path, model: Path, detector: Path, *extra) -> tuple[bytes, str]:
    """hoe-infer's JSON lines (bytes) and stderr for one recording, one thread (as a 1-CPU task)."""
    out = tmp / f"ref_{hashlib.sha1(str(source).encode()).hexdigest()[:8]}.jsonl"
    proc = subprocess.run([sys.executable, "-m", "runtime.cli", f"--{kind}", str(source), "--model", str(model),
                           "--detector", str(detector), "--output-json", str(out), "--threads", "1", "--quiet",
                           *map(str, extra)], cwd=REPO, capture_output=True, text=True, timeout=120)
    return (out.read_bytes() if out.is_file() else b""), proc.stderr


def video(path: Path, n: int = SMALL_VIDEO_FRAMES) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_video(path, (small_video_frame(i % SMALL_VIDEO_FRAMES) for i in range(n)))


def image_bag(path: Path, storage: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    bag = Bag(path, storage)
    for i, t in enumerate(stamps_ns(BAG_FRAMES)):
        bag.image("/cam/image_raw", small_video_frame(i), "bgr8", t)
    return bag.close()


def manifest(out: Path) -> dict:
    return json.loads((out / "manifest.json").read_text())["recordings"]


def leftovers(out: Path) -> list[Path]:
    return [p for p in out.rglob(".*") if p.name not in (".hoe-batch.lock",)]


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> Path:
    """rec/a.mp4 (20 frames), rec/bags/b.bag (ROS 1), rec/bags/c (ROS 2 MCAP folder), rec/bags/d.mcap (bare)."""
    root = tmp_path_factory.mktemp("rec")
    video(root / "a.mp4")
    image_bag(root / "bags" / "b", "ros1")
    image_bag(root / "bags" / "c", "mcap")
    bare = image_bag(root / "bare", "bare_mcap")
    shutil.move(bare, root / "bags" / "d.mcap")
    shutil.rmtree(root / "bare")
    return root


@pytest.fixture(scope="module")
def first_batch(cluster, recordings, hoe_model_tiny, yolox_stub_model, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    proc = hoe_batch(recordings, "--output-dir", out, "--model", hoe_model_tiny, "--detector", yolox_stub_model,
                     "--output-bag", "--output-mcap", address=cluster.gcs)
    return out, proc


KEYS = {"a.mp4": ("video", SMALL_VIDEO_FRAMES), "bags/b.bag": ("bag", BAG_FRAMES), "bags/c": ("bag", BAG_FRAMES),
        "bags/d.mcap": ("bag", BAG_FRAMES)}


def test_outputs_are_hoe_infers_byte_for_byte(first_batch, recordings, hoe_model_tiny, yolox_stub_model, tmp_path):
    out, proc = first_batch
    assert proc.returncode == EXIT_OK, proc.stderr[-3000:]
    entries = manifest(out)
    assert set(entries) == set(KEYS)
    model_sha = hashlib.sha256(hoe_model_tiny.read_bytes()).hexdigest()
    for key, (kind, frames) in KEYS.items():
        ref, _ = hoe_infer(tmp_path, kind, recordings / key, hoe_model_tiny, yolox_stub_model)
        assert (out / f"{key}.jsonl").read_bytes() == ref, key
        e = entries[key]
        assert e["state"] == "done" and e["error"] is None and e["attempts"] == 1
        assert e["frames"] == frames == json_frames(out / f"{key}.jsonl")
        assert e["model_sha256"] == model_sha and len(e["options_sha256"]) == 64 and e["time_s"] > 0
        counts = bag_counts(out / f"{key}.hoe_bag")  # the bag output, renamed as a folder, opens with rosbags
        assert counts.get("/hoe/detections") == frames, counts
        assert mcap_counts(out / f"{key}.foxglove.mcap").get("/hoe/annotations") == frames  # the mcap library
    assert leftovers(out) == []  # no temporary output, no claim
    assert "4 recordings: 4 done, 0 skipped" in proc.stdout


def test_a_second_run_does_no_work(first_batch, cluster, recordings, hoe_model_tiny, yolox_stub_model):
    out, _ = first_batch
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*")
              if p.is_file() and p.name not in ("manifest.json", ".hoe-batch.lock")}
    entries = manifest(out)
    proc = hoe_batch(recordings, "--output-dir", out, "--model", hoe_model_tiny, "--detector", yolox_stub_model,
                     "--output-bag", "--output-mcap", address=cluster.gcs)
    assert proc.returncode == EXIT_OK, proc.stderr[-3000:]
    assert "4 recordings: 0 done, 4 skipped" in proc.stdout and "0 frames" in proc.stdout
    assert {p: p.stat().st_mtime_ns for p in before} == before  # not one output written again
    assert manifest(out) == entries


def test_a_changed_option_or_model_redoes_all_and_a_moved_model_nothing(first_batch, cluster, recordings,
                                                                         hoe_model_tiny, yolox_stub_model,
                                                                         tmp_path):
    import onnx

    out = tmp_path / "out"
    shutil.copytree(first_batch[0], out)
    first = manifest(out)
    common = ["--output-dir", out, "--detector", yolox_stub_model, "--output-bag", "--output-mcap"]
    proc = hoe_batch(recordings, *common, "--model", hoe_model_tiny, "--detect-every", 2, address=cluster.gcs)
    assert proc.returncode == EXIT_OK, proc.stderr[-3000:]
    changed = manifest(out)
    assert all(changed[k]["finished_at"] >= first[k]["finished_at"] and
               changed[k]["options_sha256"] != first[k]["options_sha256"] for k in KEYS)
    ref, _ = hoe_infer(tmp_path, "video", recordings / "a.mp4", hoe_model_tiny, yolox_stub_model,
                       "--detect-every", 2)
    assert (out / "a.mp4.jsonl").read_bytes() == ref
    assert "4 recordings: 4 done, 0 skipped" in proc.stdout

    moved = tmp_path / "elsewhere" / "model.onnx"  # the same bytes under another name: nothing to do
    moved.parent.mkdir()
    shutil.copy(hoe_model_tiny, moved)
    proc = hoe_batch(recordings, *common, "--model", moved, "--detect-every", 2, address=cluster.gcs)
    assert proc.returncode == EXIT_OK and "0 done, 4 skipped" in proc.stdout, proc.stdout + proc.stderr[-2000:]

    m = onnx.load(str(moved))  # another model file (its doc string differs): everything again
    m.doc_string = "retrained"
    onnx.save(m, str(moved))
    proc = hoe_batch(recordings, *common, "--model", moved, "--detect-every", 2, address=cluster.gcs)
    assert proc.returncode == EXIT_OK and "4 done, 0 skipped" in proc.stdout, proc.stdout + proc.stderr[-2000:]
    assert {e["model_sha256"] for e in manifest(out).values()} == {hashlib.sha256(moved.read_bytes()).hexdigest()}


def holders(path: Path) -> list[int]:
    """The processes that have ``path`` open (their /proc/PID/fd links)."""
    pids = []
    for fd_dir in Path("/proc").glob("[0-9]*/fd"):
        try:
            if any(os.readlink(fd) == str(path) for fd in fd_dir.iterdir()):
                pids.append(int(fd_dir.parent.name))
        except OSError:
            continue
    return pids


def test_a_worker_killed_mid_file_is_retried_on_the_other_node(cluster, hoe_model_tiny, yolox_stub_model, tmp_path):
    rec = tmp_path / "rec"
    video(rec / "long.mp4", LONG_FRAMES)
    video(rec / "s1.mp4")
    video(rec / "s2.mp4")
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "runtime.batch.cli", str(rec), "--output-dir", str(out),
                             "--model", str(hoe_model_tiny), "--detector", str(yolox_stub_model), "--output-video",
                             "--address", cluster.gcs], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    killed, end = None, time.monotonic() + 120
    while killed is None and time.monotonic() < end and proc.poll() is None:
        for part in out.glob(".long.mp4.jsonl.part-*.jsonl"):
            claim = part.with_name(part.name[: -len(".jsonl")] + ".claim")
            if part.read_bytes().count(b"\n") >= 3 and claim.is_file():
                pids = holders(part.resolve())
                who = json.loads(claim.read_text())
                assert pids == [who["pid"]], (pids, who)
                os.kill(pids[0], signal.SIGKILL)
                killed = who
                break
        time.sleep(0.05)
    stdout, stderr = proc.communicate(timeout=180)
    assert killed is not None, f"the long recording finished before it could be killed\n{stdout}{stderr[-2000:]}"
    assert proc.returncode == EXIT_OK, stdout + stderr[-3000:]
    e = manifest(out)["long.mp4"]
    assert e["state"] == "done" and e["attempts"] == 2 and e["frames"] == LONG_FRAMES
    assert killed["node_id"][:8] not in e["node"]  # the second attempt ran on the other node
    ref, _ = hoe_infer(tmp_path, "video", rec / "long.mp4", hoe_model_tiny, yolox_stub_model)
    assert (out / "long.mp4.jsonl").read_bytes() == ref
    assert video_frames(out / "long.mp4.annotated.mp4") == LONG_FRAMES
    assert all(manifest(out)[k]["state"] == "done" for k in ("s1.mp4", "s2.mp4"))
    assert leftovers(out) == []


def test_sigterm_cancels_cleans_up_and_exits_130(cluster, hoe_model_tiny, yolox_stub_model, tmp_path):
    # 4x the long recording: the signal comes after 2 frames, and a recording that ends within the driver's next look
    # (POLL_S) is rightly kept as done; on a loaded 2-core machine 120 frames could end there (the test then failed)
    video(tmp_path / "rec" / "long.mp4", 4 * LONG_FRAMES)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "runtime.batch.cli", str(tmp_path / "rec"), "--output-dir",
                             str(out), "--model", str(hoe_model_tiny), "--detector", str(yolox_stub_model),
                             "--address", cluster.gcs], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    end = time.monotonic() + 120
    while time.monotonic() < end and proc.poll() is None:
        parts = list(out.glob(".long.mp4.jsonl.part-*.jsonl"))
        if parts and parts[0].read_bytes().count(b"\n") >= 2:
            proc.send_signal(signal.SIGTERM)
            break
        time.sleep(0.05)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "interrupted" in stderr, (proc.returncode, stdout, stderr[-2000:])
    assert manifest(out)["long.mp4"]["state"] == "pending" and leftovers(out) == []
    assert not (out / "long.mp4.jsonl").exists()


def test_bad_recordings_fail_with_hoe_infers_line_and_the_rest_is_done(cluster, hoe_model_tiny, yolox_stub_model,
                                                                        tmp_path):
    rec = tmp_path / "rec"
    video(rec / "good.mp4")
    (rec / "corrupt.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + os.urandom(2000))
    write_video(rec / "empty.avi", [], fourcc="MJPG")
    bag = Bag(rec / "no_image", "mcap")
    bag.string("/chatter", "no image here")
    bag.close()
    out = tmp_path / "out"
    proc = hoe_batch(rec, "--output-dir", out, "--model", hoe_model_tiny, "--detector", yolox_stub_model,
                     address=cluster.gcs)
    assert proc.returncode == EXIT_BROKEN, proc.stderr[-3000:]
    entries = manifest(out)
    assert entries["good.mp4"]["state"] == "done" and json_frames(out / "good.mp4.jsonl") == SMALL_VIDEO_FRAMES
    for key, kind in (("corrupt.mp4", "video"), ("empty.avi", "video"), ("no_image", "bag")):
        _, err = hoe_infer(tmp_path, kind, rec / key, hoe_model_tiny, yolox_stub_model)
        lines = [ln for ln in err.splitlines() if ln.startswith("error: ")]
        assert len(lines) == 1, err
        assert entries[key]["state"] == "failed" and entries[key]["error"] == lines[0][len("error: "):], key
        assert entries[key]["attempts"] == 1 and not (out / f"{key}.jsonl").exists()
        assert lines[0] in proc.stdout  # the closing table shows it
    assert leftovers(out) == []


def test_frames_of_a_recording_that_broke_mid_way_are_kept(cluster, hoe_model_tiny, yolox_stub_model, tmp_path):
    rec = tmp_path / "rec"
    bag = Bag(rec / "cut", "mcap")
    for i, t in enumerate(stamps_ns(6, gap_at=None)):  # message 3 is short: the stream breaks there
        bag.image("/img", small_video_frame(i) if i != 3 else small_video_frame(i)[:10], "bgr8", t,
                  height=240, width=320, step=960)
    bag.close()
    out = tmp_path / "out"
    proc = hoe_batch(rec, "--output-dir", out, "--model", hoe_model_tiny, "--detector", yolox_stub_model,
                     address=cluster.gcs)
    assert proc.returncode == EXIT_BROKEN, proc.stderr[-3000:]
    e = manifest(out)["cut"]
    assert e["state"] == "failed" and "message 3" in e["error"] and e["frames"] == 3
    assert json_frames(out / "cut.jsonl") == 3 and e["outputs"] == {"json": "cut.jsonl"}
    assert leftovers(out) == []


def test_a_batch_through_the_ray_client(cluster, hoe_model_tiny, yolox_stub_model, tmp_path):
    video(tmp_path / "rec" / "a.mp4")
    out = tmp_path / "out"
    proc = hoe_batch(tmp_path / "rec", "--output-dir", out, "--model", hoe_model_tiny, "--detector",
                     yolox_stub_model, address=cluster.client)
    assert proc.returncode == EXIT_OK, proc.stderr[-3000:]
    ref, _ = hoe_infer(tmp_path, "video", tmp_path / "rec" / "a.mp4", hoe_model_tiny, yolox_stub_model)
    assert (out / "a.mp4.jsonl").read_bytes() == ref and manifest(out)["a.mp4"]["state"] == "done"


def test_usage_and_setup_errors_are_one_line(tmp_path, hoe_model_tiny, yolox_stub_model, capsys):
    from runtime.batch.cli import main

    video(tmp_path / "rec" / "a.mp4")
    cases = [
        ([tmp_path / "nope", "--output-dir", tmp_path / "o", "--model", hoe_model_tiny, "--detector",
          yolox_stub_model], 1, "input"),
        ([tmp_path / "rec", "--output-dir", tmp_path / "o", "--model", tmp_path / "m.onnx", "--detector",
          yolox_stub_model], 1, "file not found"),
        ([tmp_path / "rec", "--output-dir", tmp_path / "o", "--model", hoe_model_tiny, "--detector",
          yolox_stub_model, "--retries", "-1"], 2, "--retries"),
        ([tmp_path / "rec", "--output-dir", tmp_path / "o", "--model", hoe_model_tiny, "--detector",
          yolox_stub_model, "--address", "nonsense"], 2, "--address"),
    ]
    for args, code, fragment in cases:
        assert main([str(a) for a in args]) == code, args
        err = capsys.readouterr().err
        errors = [ln for ln in err.splitlines() if ln.startswith("error:")]
        assert len(errors) == 1 and fragment in errors[0] and "Traceback" not in err, (args, err)
    with pytest.raises(SystemExit) as stop:  # argparse: a missing option is exit 2 with its usage line
        main(["x", "--output-dir", str(tmp_path / "o"), "--model", str(hoe_model_tiny)])
    assert stop.value.code == 2 and "--detector" in capsys.readouterr().err


def test_a_cluster_without_its_token_is_one_line(cluster, tmp_path, hoe_model_tiny, yolox_stub_model,
                                                 monkeypatch):
    monkeypatch.delenv("RAY_AUTH_TOKEN")
    monkeypatch.setenv("RAY_AUTH_TOKEN_PATH", str(tmp_path / "no_token"))
    video(tmp_path / "rec" / "a.mp4")
    proc = hoe_batch(tmp_path / "rec", "--output-dir", tmp_path / "o", "--model", hoe_model_tiny, "--detector",
                     yolox_stub_model, address=cluster.gcs, timeout=120)
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("error: ")]
    assert proc.returncode == 1 and len(errors) == 1 and "needs its token" in errors[0], proc.stderr[-2000:]


def test_an_unreachable_cluster_is_one_line(tmp_path, hoe_model_tiny, yolox_stub_model):
    video(tmp_path / "rec" / "a.mp4")
    proc = hoe_batch(tmp_path / "rec", "--output-dir", tmp_path / "o", "--model", hoe_model_tiny, "--detector",
                     yolox_stub_model, address=f"127.0.0.1:{free_port()}", timeout=120)
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("error: ")]
    assert proc.returncode == 1 and len(errors) == 1 and "cannot start or reach the Ray cluster" in errors[0], \
        proc.stderr[-2000:]
