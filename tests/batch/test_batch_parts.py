"""hoe-batch's parts without a cluster: which recordings a command line names and where their outputs go, the
options' hash, the manifest's skip rule, a shipped model file, the progress line. The references are written
out by hand (the expected keys and paths, the ETA's arithmetic), or hashlib's sha256 of the bytes."""
from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path

import pytest

from runtime.batch.inputs import find_recordings, output_paths, stale_temps, temp_path
from runtime.batch.manifest import Manifest
from runtime.batch.options import build_parser, infer_args, infer_options, options_digest, output_kinds
from runtime.batch.report import BatchProgress, Counts, duration
from runtime.batch.task import ShippedFile, local_file
from runtime.errors import HoeError


def touch(path: Path, data: bytes = b"x") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


def test_folders_files_and_globs_mirror_below_their_common_folder(tmp_path):
    d = tmp_path / "data"
    for rel in ("mon/a.mp4", "mon/deep/b.avi", "mon/notes.txt", "mon/.hidden.mp4", "tue/a.mp4", "tue/c.bag",
                "tue/d.mcap", "tue/ros2/metadata.yaml", "tue/ros2/ros2_0.mcap"):
        touch(d / rel)
    keys = [r.key for r in find_recordings([str(d / "mon"), str(d / "tue")])]
    assert keys == ["mon/a.mp4", "mon/deep/b.avi", "tue/a.mp4", "tue/c.bag", "tue/d.mcap", "tue/ros2"]
    kinds = {r.key: r.kind for r in find_recordings([str(d)])}
    assert kinds["tue/ros2"] == "bag" and kinds["mon/a.mp4"] == "video" and kinds["tue/c.bag"] == "bag"
    assert [r.key for r in find_recordings([str(d / "mon" / "a.mp4")])] == ["a.mp4"]
    assert [r.key for r in find_recordings([str(d / "**" / "a.mp4")])] == ["mon/a.mp4", "tue/a.mp4"]
    ros2 = next(r for r in find_recordings([str(d / "tue")]) if r.key == "ros2")
    assert ros2.size == 2  # the bag folder's two files, one byte each


def test_input_errors(tmp_path):
    touch(tmp_path / "x" / "a.mp4")
    touch(tmp_path / "y" / "a.mp4")
    touch(tmp_path / "readme.txt")
    (tmp_path / "empty").mkdir()
    same_names = find_recordings([str(tmp_path / "x" / "a.mp4"), str(tmp_path / "y" / "a.mp4")])
    assert [r.key for r in same_names] == ["x/a.mp4", "y/a.mp4"]  # two files of one name: their folders kept
    for arg, fragment in ((tmp_path / "nope.mp4", "not found"), (tmp_path / "readme.txt", "neither a video"),
                          (tmp_path / "empty", "holds no video"), (tmp_path / "*.mkv", "matches no video")):
        with pytest.raises(HoeError, match=fragment):
            find_recordings([str(arg)])
    out = tmp_path / "x"  # the output folder's own files are never inputs
    assert [r.key for r in find_recordings([str(tmp_path / "y"), str(out)], out_dir=out)] == ["y/a.mp4"]


def test_output_and_temporary_names(tmp_path):
    paths = output_paths(tmp_path, "mon/a.mp4", ("json", "video", "bag", "mcap"))
    assert {k: p.relative_to(tmp_path).as_posix() for k, p in paths.items()} == {
        "json": "mon/a.mp4.jsonl", "video": "mon/a.mp4.annotated.mp4", "bag": "mon/a.mp4.hoe_bag",
        "mcap": "mon/a.mp4.foxglove.mcap"}
    t = temp_path(paths["video"], "ab12")
    assert t.name == ".a.mp4.annotated.mp4.part-ab12.mp4" and t.parent == paths["video"].parent
    touch(t)
    touch(temp_path(paths["video"], "cd34"))
    touch(temp_path(paths["json"], "ab12"))
    assert [p.name for p in stale_temps(paths["video"])] == [".a.mp4.annotated.mp4.part-ab12.mp4",
                                                              ".a.mp4.annotated.mp4.part-cd34.mp4"]


def parse(*extra):
    return build_parser().parse_args(["in", "--output-dir", "o", "--model", "m.onnx", "--detector", "d.onnx",
                                      *extra])


def test_hoe_infer_options_are_borrowed_and_per_file_ones_set():
    args = parse("--detect-every", "3", "--topic", "/cam", "--camera-height", "1.2", "--output-video")
    opts = infer_options(args)
    assert opts["detect_every"] == 3 and opts["camera_height"] == 1.2 and "threads" not in opts
    assert output_kinds(args) == ("json", "video")
    ns = infer_args(opts, "video", "/r/a.mp4", {"json": "/o/a.jsonl", "video": "/o/a.mp4"}, threads=2)
    assert (ns.video, ns.bag, ns.output_json, ns.output_video, ns.output_bag, ns.threads, ns.quiet) == \
        ("/r/a.mp4", None, "/o/a.jsonl", "/o/a.mp4", None, 2, True)
    assert ns.topic is None  # a bag-only option is not passed to a video
    ns = infer_args(opts, "bag", "/r/b.bag", {"json": "/o/b.jsonl"}, threads=1, files={"model": "/cache/m.onnx"})
    assert (ns.bag, ns.video, ns.topic, ns.model, ns.detect_every) == ("/r/b.bag", None, "/cam", "/cache/m.onnx", 3)
    with pytest.raises(SystemExit):  # hoe-infer's per-file options are not hoe-batch's
        parse("--output-json", "x.jsonl")
    with pytest.raises(SystemExit):
        parse("--boxes", "b.jsonl")


def test_options_hash_follows_what_changes_the_outputs():
    hashes = {"model": "aa", "detector": "bb"}
    base = options_digest(infer_options(parse()), ("json",), hashes)
    moved = infer_options(parse())
    moved["model"] = "/elsewhere/same_bytes.onnx"
    assert options_digest(moved, ("json",), hashes) == base  # files count by content, not by path
    assert options_digest(infer_options(parse("--prefetch")), ("json",), hashes) == base  # speed only
    assert options_digest(infer_options(parse("--detect-every", "2")), ("json",), hashes) != base
    assert options_digest(infer_options(parse()), ("json", "video"), hashes) != base
    assert options_digest(infer_options(parse()), ("json",), {"model": "aa", "detector": "cc"}) != base


def test_manifest_skips_only_what_is_done_alike(tmp_path):
    rec = find_recordings([str(touch(tmp_path / "in" / "a.mp4", b"12345"))])[0]
    out = tmp_path / "out"
    touch(out / "a.mp4.jsonl")
    m = Manifest(out)
    e = m.entry(rec)
    e.options_sha256, e.model_sha256, e.input_size, e.input_mtime_ns = "o", "m", rec.size, rec.mtime_ns
    e.outputs = {"json": "a.mp4.jsonl"}
    m.finish(e, "done")
    m.save()
    again = Manifest(out)
    assert again.is_done(rec, "o", "m", out)
    assert not again.is_done(rec, "o2", "m", out) and not again.is_done(rec, "o", "m2", out)
    changed = find_recordings([str(touch(tmp_path / "in" / "a.mp4", b"123456"))])[0]
    assert not again.is_done(changed, "o", "m", out)  # the recording itself changed
    (out / "a.mp4.jsonl").unlink()
    assert not again.is_done(rec, "o", "m", out)  # an output was removed
    (out / "manifest.json").write_text("{not json")
    with pytest.raises(HoeError, match="not a hoe-batch manifest"):
        Manifest(out)


def test_a_shipped_model_is_used_where_the_path_matches_else_fetched_once(tmp_path):
    data = b"model bytes"
    sha = hashlib.sha256(data).hexdigest()
    here = touch(tmp_path / "m.onnx", data)
    fetched = []

    def fetch(ref):
        fetched.append(ref)
        return data

    assert local_file(ShippedFile(str(here), sha, len(data), ref="REF"), fetch, tmp_path / "cache") == str(here)
    assert fetched == []
    gone = ShippedFile(str(tmp_path / "not_on_this_machine.onnx"), sha, len(data), ref="REF")
    copy = local_file(gone, fetch, tmp_path / "cache")
    assert Path(copy).read_bytes() == data and fetched == ["REF"]
    assert local_file(gone, fetch, tmp_path / "cache") == copy and fetched == ["REF"]  # once per machine
    touch(tmp_path / "other.onnx", b"other bytes!")  # same size, other bytes: not the model
    with pytest.raises(HoeError, match="ship-limit-mb"):
        local_file(ShippedFile(str(tmp_path / "other.onnx"), hashlib.sha256(b"x").hexdigest(), 12), fetch,
                   tmp_path / "cache2")


def test_progress_line_rate_and_eta(monkeypatch):
    clock = iter([0.0, 0.0, 10.0, 10.0])
    monkeypatch.setattr("runtime.batch.report.time.perf_counter", lambda: next(clock))
    stream = io.StringIO()
    p = BatchProgress(stream=stream)
    p.frames_per_byte = 0.001  # 1 frame per kB, from the recordings finished so far
    c = Counts(todo=8, done=3, failed=1, running=2)
    p.update(c, frames=0, remaining_bytes=0, live_frames=0)
    p.update(c, frames=500, remaining_bytes=2_000_000, live_frames=200, force=True)
    # 500 frames in 10 s = 50 FPS; 2 MB left = 2000 frames, 200 of them written: 1800 / 50 = 36 s
    assert stream.getvalue().strip() == ("hoe-batch: 3/8 done, 2 running, 1 failed | 50.0 FPS over all workers | "
                                         "10s elapsed, ETA 36s")
    assert (duration(59.6), duration(61), duration(3725)) == ("1m00s", "1m01s", "1h02m")


class FakeRay:
    """Stands in for the ``ray`` module where the Scheduler calls it (remote, options, wait, get, nodes, cancel),
    with Ray's own exception classes; each submitted attempt runs ``attempt(job, options)`` at once, whose
    return value or exception is what ``ray.get`` gives."""

    NODES = ("a" * 56, "b" * 56)

    def __init__(self, attempt):
        import ray.exceptions

        self.exceptions, self.attempt, self.submitted = ray.exceptions, attempt, []

    def remote(self, fn):
        fake = self

        class Remote:
            def options(self, **options):
                class Bound:
                    def remote(self, job):
                        fake.submitted.append(options)
                        try:
                            return ("ok", fake.attempt(job, options))
                        except Exception as e:
                            return ("raise", e)

                return Bound()

        return Remote()

    def nodes(self):
        return [{"NodeID": n, "Alive": True, "Resources": {"CPU": 1.0}} for n in self.NODES]

    def wait(self, refs, num_returns, timeout):
        return list(refs), []

    def get(self, ref, timeout=None):
        kind, value = ref
        if kind == "raise":
            raise value
        return value

    def cancel(self, ref, force=False):
        pass


def test_a_dying_worker_is_retried_elsewhere_then_failed_with_the_reason(tmp_path):
    ray = pytest.importorskip("ray")  # the optional [batch] extra: its exceptions and scheduling strategy

    from runtime.batch.schedule import Scheduler
    from runtime.batch.task import Job

    job = Job("a.mp4", "video", "/r/a.mp4", {"json": str(tmp_path / "a.mp4.jsonl")}, "", {}, {})
    left = []

    def dies_on_node_a(j, options):  # starts (claim + a partial output), then its worker dies
        j.claim().write_text(json.dumps({"node_id": FakeRay.NODES[0], "pid": 1}))
        touch(j.temps()["json"], b'{"frame": 0}\n')
        left.extend(j.leftovers())
        raise ray.exceptions.WorkerCrashedError()

    fake = FakeRay(dies_on_node_a)
    finished = []
    Scheduler(fake, [job], cpus_per_task=1, retries=2, on_start=lambda *a: None, on_finish=finished.append,
              on_poll=lambda live: None).run()
    assert len(fake.submitted) == 3  # the first attempt and two retries
    assert "scheduling_strategy" not in fake.submitted[0]
    assert [o["scheduling_strategy"].node_id for o in fake.submitted[1:]] == [FakeRay.NODES[1]] * 2
    assert all(o["scheduling_strategy"].soft and o["max_retries"] == 0 for o in fake.submitted[1:])
    [f] = finished
    assert (f.state, f.attempts, f.error) == ("failed", 3, "its worker died (killed, or crashed) (3 attempts)")
    assert left and not any(p.exists() for p in left)  # every attempt's temporary output and claim removed


def test_version_and_a_bad_option(capsys):
    from runtime.batch.cli import main
    from runtime.errors import package_version

    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0 and capsys.readouterr().out.strip() == f"hoe-batch {package_version()}"
    with pytest.raises(SystemExit) as stop:
        main(["--no-such-option"])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.startswith("usage: hoe-batch") and "hoe-batch: error: " in err
