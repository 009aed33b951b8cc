"""One set of conventions for every command (docs/runtime.md, "Exit codes"): ``--version``, exit 2 for usage
errors, 130 for Ctrl-C and SIGTERM, and help texts whose stated defaults are the defaults the code uses.

The commands are found, not listed: every module of export/, bench/ and demo/ that runs as ``python -m``
(an ``if __name__ == "__main__"`` block or a ``__main__.py``), plus ``hoe-infer``. A new command is checked
without anyone remembering to add it here.
"""
from __future__ import annotations

import ast
import contextlib
import dataclasses
import io
import os
import re
import runpy
import signal
import subprocess
import sys
import time
import warnings

import pytest

from runtime.errors import EXIT_INTERRUPTED, EXIT_USAGE, package_version

from conftest import REPO


def command_modules() -> list[str]:
    mods = []
    for pkg in ("export", "bench", "demo"):
        for path in sorted((REPO / pkg).rglob("*.py")):
            rel = path.relative_to(REPO).with_suffix("")
            text = path.read_text(encoding="utf-8")
            if path.name == "__main__.py":
                mods.append(".".join(rel.parts[:-1]))
            elif 'if __name__ == "__main__"' in text and not (path.parent / "__main__.py").exists():
                if not path.stem.endswith("_worker"):  # a bench's own subprocess (another venv), not a command
                    mods.append(".".join(rel.parts))
    return sorted(set(mods))


COMMANDS = command_modules()


def run_module(mod: str, *argv: str) -> tuple[int, str, str]:
    """``python -m mod argv...`` in this process (runpy, the same ``__main__`` path): exit code, stdout, stderr."""
    out, err = io.StringIO(), io.StringIO()
    old_argv = sys.argv
    sys.argv = [mod, *argv]
    code = 0
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            runpy.run_module(mod, run_name="__main__", alter_sys=True)
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        sys.argv = old_argv
    return code, out.getvalue(), err.getvalue()


def test_the_commands_were_found():
    assert {"export.to_onnx", "export.train", "bench.latency", "bench.soak", "demo"} <= set(COMMANDS)
    assert len(COMMANDS) >= 15


@pytest.mark.parametrize("mod", COMMANDS)
def test_every_command_has_version_and_refuses_a_bad_option_with_2(mod):
    code, out, err = run_module(mod, "--version")
    assert code == 0 and out.strip() == f"python -m {mod} {package_version()}", (out, err)
    code, out, err = run_module(mod, "--no-such-option")
    assert code == EXIT_USAGE, (code, out, err[-500:])
    assert err.startswith("usage: ") and f"python -m {mod}: error: " in err  # argparse's own two-part message


@pytest.mark.parametrize("entry,prog", [("runtime.cli", "hoe-infer"), ("runtime.ros.node", "hoe-ros2"),
                                        ("runtime.batch.cli", "hoe-batch")])
def test_console_scripts_version_and_bad_option(entry, prog):
    """hoe-infer, hoe-ros2 (its own options, before --ros-args; with or without rclpy) and hoe-batch follow the same
    conventions."""
    import importlib

    main = importlib.import_module(entry).main
    with pytest.raises(SystemExit) as e, contextlib.redirect_stdout(io.StringIO()) as out:
        main(["--version"])
    assert e.value.code == 0 and out.getvalue().strip() == f"{prog} {package_version()}"
    with pytest.raises(SystemExit) as e, contextlib.redirect_stderr(io.StringIO()):
        main(["--no-such-option"])
    assert e.value.code == EXIT_USAGE


def test_version_is_the_pyproject_version():
    text = (REPO / "pyproject.toml").read_text(encoding="utf-8")
    assert f'version = "{package_version()}"' in text


@pytest.mark.parametrize("mod", COMMANDS)
def test_every_command_runs_behind_the_guard(mod):
    """Each command's entry calls ``guarded_main`` (HoeError -> one line, SIGTERM/Ctrl-C -> 130), read from the
    source of the module ``python -m`` runs and the modules it names for its ``main``."""
    path = REPO / (mod.replace(".", "/") + ("/__main__.py" if (REPO / mod.replace(".", "/")).is_dir() else ".py"))
    names = {n.id for n in ast.walk(ast.parse(path.read_text(encoding="utf-8"))) if isinstance(n, ast.Name)}
    names |= {n.attr for n in ast.walk(ast.parse(path.read_text(encoding="utf-8"))) if isinstance(n, ast.Attribute)}
    assert "guarded_main" in names, f"{mod}: its main does not go through runtime.errors.guarded_main"


GUARDED_SIGTERM = """
import os, signal, sys, time
from runtime.errors import guarded_main
target = sys.argv[1]
seen = {}
def run(argv):
    with open(target, "w") as f:
        f.write("finished frame\\n")
        seen["file"] = f
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # never reached: the handler raises
        f.write("never\\n")
    return 0
before = signal.getsignal(signal.SIGTERM)
code = guarded_main(run, [])
assert seen["file"].closed and signal.getsignal(signal.SIGTERM) == before
sys.exit(code)
"""


def test_guarded_main_turns_sigterm_into_130_and_closes_outputs(tmp_path):
    """SIGTERM while a command runs: the ``with`` blocks unwind (the file is closed, its content flushed), the
    handler is put back, and the exit code is 130, not the 143 of the default action. In a fresh interpreter:
    the test process has other libraries' signal handlers installed by earlier tests."""
    target = tmp_path / "out.txt"
    proc = subprocess.run([sys.executable, "-c", GUARDED_SIGTERM, str(target)], cwd=REPO, capture_output=True,
                          text=True, timeout=60, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert proc.returncode == EXIT_INTERRUPTED, proc.stderr[-1000:]
    assert target.read_text() == "finished frame\n" and proc.stderr.strip() == "interrupted"


def test_a_real_command_exits_130_on_sigterm(tmp_path):
    """``python -m export.synthetic`` rendering many images, SIGTERM once the first images are on disk."""
    out = tmp_path / "syn"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-m", "export.synthetic", "--out", str(out), "--count", "100000"],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    images = out / "images"  # the data set's writer puts the images there
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (images.is_dir() and len(os.listdir(images)) >= 3):
        time.sleep(0.1)
    assert time.monotonic() < deadline, "no image was written in 60 s"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == EXIT_INTERRUPTED, err[-1000:]
    assert "interrupted" in err and "Traceback" not in err


# ------------------------------------------------------------------------------- help texts and defaults

def _stated_default(help_text: str) -> str | None:
    m = re.search(r"\(default:? ([^;,)]+)", help_text or "")
    return m.group(1).strip() if m else None


def test_hoe_infer_help_defaults_are_the_code_defaults():
    """Every ``(default X`` in an option's help equals the option's real default, and every option that feeds a
    PipelineConfig setting unchanged has that setting's default."""
    from runtime.cli import PIPELINE_OPTIONS, build_parser
    from runtime.pipeline import PipelineConfig

    parser = build_parser()
    checked = 0
    for action in parser._actions:
        stated = _stated_default(action.help)
        if stated is None or action.default is None:
            continue
        number = re.match(r"-?[0-9.]+", stated)
        if number and isinstance(action.default, (int, float)) and not isinstance(action.default, bool):
            assert float(number.group(0)) == pytest.approx(float(action.default)), (action.dest, stated)
        else:
            assert str(action.default) in stated, (action.dest, stated, action.default)
        checked += 1
    assert checked >= 6
    fields = {f.name: f.default for f in dataclasses.fields(PipelineConfig)}
    defaults = {a.dest: a.default for a in parser._actions}
    for dest, field in PIPELINE_OPTIONS.items():
        assert defaults[dest] == fields[field], (dest, defaults[dest], fields[field])


def test_hoe_infer_help_names_every_detector_kind_and_the_birth_score():
    from runtime.cli import build_parser
    from runtime.track.tracker import TrackerConfig

    helps = {a.dest: a.help for a in build_parser()._actions}
    assert all(k in helps["detector"] for k in ("YOLOX", "ultralytics", "RTMDet"))
    birth = 0.5 + TrackerConfig.birth_margin
    assert f"{birth:g}" in helps["score_thr"] % {}


def test_hoe_infer_help_holds_no_benchmark_figures():
    """Figures live in bench/README.md's tables (one source): an option's help says what it does and points there.
    A measured figure is a decimal number with a unit (ms, FPS, deg, x eager)."""
    from runtime.cli import build_parser

    figure = re.compile(r"\d+\.\d+ ?(ms|FPS|deg|x\b)")
    for action in build_parser()._actions:
        text = (action.help or "") % {"default": action.default, "prog": "hoe-infer"}
        assert not figure.search(text), (action.dest, figure.search(text).group(0))
    assert figure.search("13.9 ms a crop") and figure.search("every:3 costs 0.6 deg") and figure.search("4.9x eager")


def test_robot_option_defaults_are_the_stage_defaults():
    from runtime.cli import build_parser
    from runtime.io.sources import DEFAULT_STREAM_TIMEOUT_S
    from runtime.robot.depth import DepthConfig
    from runtime.robot.frame import FollowConfig

    d = {a.dest: a.default for a in build_parser()._actions}
    assert d["follow_distance"] == FollowConfig().distance_m
    assert d["depth_noise"] == DepthConfig().noise_k
    assert d["stream_timeout"] == DEFAULT_STREAM_TIMEOUT_S


# ------------------------------------------------------------------------------- packaging

def test_another_distribution_with_our_package_names_is_refused(tmp_path):
    """A distribution that also installs a top-level ``runtime`` (as a wheel without top_level.txt lists it in
    RECORD) is found, and every command then refuses to run with one line and exit 1."""
    from runtime.errors import EXIT_ERROR, CommandParser, other_owners

    info = tmp_path / "some_runtime_lib-2.0.dist-info"
    info.mkdir()
    (info / "RECORD").write_text("runtime/__init__.py,sha256=abc,10\nsome_runtime_lib-2.0.dist-info/RECORD,,\n")
    other = tmp_path / "unrelated-1.0.dist-info"
    other.mkdir()
    (other / "top_level.txt").write_text("unrelated\n")
    assert other_owners([str(tmp_path)]) == {"runtime": ["some_runtime_lib"]}
    assert other_owners([str(REPO)]) == {}  # the tree itself, and this checkout's own metadata, are no clash
    sys.path.insert(0, str(tmp_path))
    try:
        err = io.StringIO()
        with pytest.raises(SystemExit) as e, contextlib.redirect_stderr(err):
            CommandParser(prog="hoe-infer")
        assert e.value.code == EXIT_ERROR
        line = err.getvalue().strip()
        assert "\n" not in line and "some_runtime_lib" in line and "'runtime'" in line and "virtual environment" in line
    finally:
        sys.path.remove(str(tmp_path))


def test_the_packages_are_found_not_listed():
    """pyproject.toml lets setuptools find every package (the wings included); each runtime wing is one."""
    text = (REPO / "pyproject.toml").read_text(encoding="utf-8")
    assert "[tool.setuptools.packages.find]" in text and "packages = [" not in text
    from setuptools import find_packages

    found = set(find_packages(str(REPO), include=["runtime*", "export*", "bench*", "demo*"]))
    on_disk = {".".join(p.parent.relative_to(REPO).parts) for pkg in ("runtime", "export", "bench", "demo")
               for p in (REPO / pkg).rglob("__init__.py")}
    assert found == on_disk and {f"runtime.{w}" for w in ("detect", "track", "hoe", "robot", "ros", "io")} <= found
    assert (REPO / "LICENSE").is_file() and "Apache License" in (REPO / "LICENSE").read_text()

