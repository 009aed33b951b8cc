"""The README against the code: every command line in its ``bash`` blocks parses with the real command's parser
(a dry run: the options exist, the values parse, nothing runs), every script and extra it names exists, it
stays short, and it carries the "not verified here" table."""
from __future__ import annotations

import argparse
import contextlib
import io
import re
import runpy
import shlex
import sys

import pytest

from runtime.errors import CommandParser

from conftest import REPO

README = (REPO / "README.md").read_text(encoding="utf-8")


def command_lines(text: str) -> list[list[str]]:
    """The command lines of the ``bash`` blocks: continuation lines joined, comments dropped, split as a shell
    splits them."""
    lines = []
    for block in re.findall(r"```bash\n(.*?)```", text, re.S):
        joined = re.sub(r"\\\n\s*", " ", block)
        for line in joined.splitlines():
            words = shlex.split(line, comments=True)
            if words:
                lines.append(words)
    return lines


COMMANDS = command_lines(README)


class DryRun(Exception):
    def __init__(self, namespace):
        self.namespace = namespace


@contextlib.contextmanager
def dry_parsing(monkeypatch):
    """Every CommandParser parses for real (exit 2 on a bad option), then stops the command."""
    def parse_then_stop(self, args=None, namespace=None):
        raise DryRun(argparse.ArgumentParser.parse_args(self, args, namespace))

    with monkeypatch.context() as m:
        m.setattr(CommandParser, "parse_args", parse_then_stop)
        yield


def dry_run(words: list[str], monkeypatch) -> argparse.Namespace:
    err = io.StringIO()
    with dry_parsing(monkeypatch), contextlib.redirect_stderr(err), pytest.raises(DryRun) as stop:
        if words[0] == "hoe-infer":
            from runtime.cli import main

            main(words[1:])
        elif words[0] == "hoe-batch":
            from runtime.batch.cli import main

            main(words[1:])
        elif words[:2] == ["python", "-m"]:
            old = sys.argv
            sys.argv = [words[2], *words[3:]]
            try:
                runpy.run_module(words[2], run_name="__main__", alter_sys=True)
            finally:
                sys.argv = old
        else:
            raise AssertionError(f"no dry run for {words}")
    return stop.value.namespace


def test_the_readme_is_short_and_says_what_is_not_verified():
    assert len(README.splitlines()) <= 150
    assert "not verified here" in README
    table = README[README.index("not verified here"):]
    for unverified in ("CUDA", "TensorRT", "RTSP", "official weights"):
        assert unverified in table


def test_the_readme_has_the_two_commands_and_they_exist():
    assert ["bash", "scripts/demo.sh"] in COMMANDS and ["bash", "scripts/test.sh"] in COMMANDS
    assert (REPO / ".ci" / "run").read_text().count("scripts/test.sh") == 1  # CI runs the README's test command


@pytest.mark.parametrize("words", [w for w in COMMANDS if w[0] in ("hoe-infer", "python")],
                         ids=lambda w: " ".join(w[:3]))
def test_every_command_line_parses(words, monkeypatch):
    dry_run(words, monkeypatch)


def test_the_dry_run_catches_a_wrong_option(monkeypatch):
    with pytest.raises(SystemExit) as e, contextlib.redirect_stderr(io.StringIO()):
        dry_run(["hoe-infer", "--video", "a.mp4", "--model", "m.onnx", "--boxes", "b", "--no-such"], monkeypatch)
    assert e.value.code == 2


def test_hoe_ros2_lines_name_real_parameters():
    """hoe-ros2's lines: each ``-p name:=value`` is a declared parameter of the node and the value has its type."""
    from runtime.ros.node_params import PARAMETERS

    lines = [w for w in COMMANDS if w[0] == "hoe-ros2"]
    assert lines
    for words in lines:
        assert "--ros-args" in words
        pairs = [words[i + 1] for i, w in enumerate(words) if w == "-p"]
        assert pairs
        for pair in pairs:
            name, value = pair.split(":=", 1)
            assert name in PARAMETERS, f"README: hoe-ros2 has no parameter {name}"
            default = PARAMETERS[name][0]
            if isinstance(default, float):
                float(value)
            elif isinstance(default, bool):
                assert value in ("true", "false")
            elif isinstance(default, int):
                int(value)


def test_scripts_extras_and_docs_it_names_exist():
    for words in COMMANDS:
        if words[0] == "bash":
            assert (REPO / words[1]).is_file(), words
    pyproject = (REPO / "pyproject.toml").read_text(encoding="utf-8")
    for extra in re.findall(r'pip install "?\.\[([a-z0-9,]+)\]', README):
        for name in extra.split(","):
            assert re.search(rf"^{name} = \[", pyproject, re.M), f"README names the extra [{name}]"
    for doc in set(re.findall(r"docs/[a-z_0-9]+\.md", README)):
        assert (REPO / doc).is_file(), doc
