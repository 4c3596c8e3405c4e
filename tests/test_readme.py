"""The README's command blocks, as written: each says how it is checked, and those that can run here run.

Every ``sh`` or ``python`` block, and every console block (``$ `` lines), carries a note just above it,
``<!-- readme: KIND (why) -->``:

- ``demo``: each command runs, as written, against a running ``mrr demo`` (the default port, as a user's);
- ``terminals``: each line is a terminal of its own: a service (or a command ending in ``&``) is started and
  left running, any other command (``mrr ...``, or ``python examples/NAME.py ...``) runs to completion while the
  services come up;
- ``synopsis``: a command's form with placeholders (``LOG.csv``, ``[--out DIR]``): every option it names must
  be one its command takes;
- ``skip``: not run here, the note saying why.

A command that exits with an error fails the test with its output. ``mrr`` runs as ``python -m mrr_cli``
(the entry point ``pip`` writes calls the same ``main``).
"""

from __future__ import annotations

import os
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from mrr_cli.main import build_parser
from mrr_cli.processes import port_free

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
KINDS = ("demo", "terminals", "synopsis", "skip")
NOTE = re.compile(r"<!-- readme: (\w+)(?: \((.+)\))? -->")
# commands that run until stopped: started in the background, checked alive, then interrupted
SERVICES = {"router", "supervisor", "agent", "sim", "dashboard", "foxglove", "ros2-diagnostics"}
# how long a client command may keep failing while the services it asks come up [s]
COME_UP = 30.0
# how long a service must stay up to count as running [s]
STAYS_UP = 3.0
DEFAULT_PORT = 7447


@dataclass(frozen=True)
class Block:
    line: int  # of the opening fence, 1-based
    lang: str
    kind: str | None
    why: str | None
    text: str

    @property
    def console(self) -> bool:
        return self.lang == "" and any(x.startswith("$ ") for x in self.text.splitlines())

    def shown(self) -> list[str]:
        """A console block's output as the README shows it, one text per ``$`` command."""
        out: list[list[str]] = []
        for x in self.text.splitlines():
            if x.startswith("$ "):
                out.append([])
            elif out:
                out[-1].append(x)
        return ["\n".join(lines) for lines in out]

    @property
    def commands(self) -> list[str]:
        """The commands, one per terminal: continuation lines joined, comments and ``$`` prompts gone, lines of
        several ``&`` commands split (each keeps its ``&``)."""
        lines = self.text.splitlines()
        if self.console:
            lines = [x[2:] for x in lines if x.startswith("$ ")]
        joined: list[str] = []
        for raw in lines:
            if joined and joined[-1].endswith("\\"):
                joined[-1] = joined[-1][:-1] + " " + raw.strip()
            else:
                joined.append(raw.strip())
        out = []
        for full in joined:
            line = re.split(r"(?:^|\s)#", full, maxsplit=1)[0].strip()
            if not line:
                continue
            out += [part.strip() + " &" for part in line.split("&")[:-1] if part.strip()] if "&" in line else [line]
        return out


def readme_blocks() -> list[Block]:
    lines = README.read_text().splitlines()
    blocks, k = [], 0
    while k < len(lines):
        m = re.match(r"^```(\w*)\s*$", lines[k])
        if not m:
            k += 1
            continue
        end = next(j for j in range(k + 1, len(lines)) if lines[j].startswith("```"))
        before = next((lines[j] for j in range(k - 1, -1, -1) if lines[j].strip()), "")
        note = NOTE.fullmatch(before.strip())
        blocks.append(
            Block(
                k + 1,
                m.group(1),
                note.group(1) if note else None,
                note.group(2) if note else None,
                "\n".join(lines[k + 1 : end]),
            )
        )
        k = end + 1
    return blocks


BLOCKS = readme_blocks()


def _of(kind: str) -> list[Block]:
    return [b for b in BLOCKS if b.kind == kind]


def _id(block: Block) -> str:
    return f"line{block.line}"


def _is_mrr(argv: list[str]) -> bool:
    return bool(argv) and argv[0] in ("mrr", ".venv/bin/mrr")


def _is_example(argv: list[str]) -> bool:
    """``python examples/NAME.py ...``: one of the project's example scripts, run with the test's Python."""
    return len(argv) > 1 and argv[0] == "python" and argv[1].startswith("examples/") and argv[1].endswith(".py")


def _options() -> dict[str, set[str]]:
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return {
        name: {s for action in parser._actions for s in action.option_strings}
        for name, parser in sub.choices.items()  # type: ignore[union-attr]
    }


# ---------------------------------------------------------------- every block says how it is checked
def test_every_command_block_says_how_it_is_checked() -> None:
    unnoted = [b.line for b in BLOCKS if (b.lang in ("sh", "python") or b.console) and b.kind is None]
    assert unnoted == [], f"README.md: command blocks at lines {unnoted} need a <!-- readme: KIND --> note above"
    wrong = [(b.line, b.kind) for b in BLOCKS if b.kind is not None and b.kind not in KINDS]
    assert wrong == [], f"README.md: unknown kinds {wrong} (known: {KINDS})"
    assert all(b.why for b in _of("skip")), "a skipped block says why"
    assert _of("demo") and _of("terminals") and _of("synopsis")  # the parse found them


@pytest.mark.parametrize("block", [b for b in BLOCKS if b.kind in ("demo", "terminals", "synopsis")], ids=_id)
def test_every_option_named_is_one_its_command_takes(block: Block) -> None:
    options = _options()
    for command in block.commands:
        argv = command.replace("[", " ").replace("]", " ").replace("|", " ").split()
        if not _is_mrr(argv):
            continue
        name = argv[1]
        assert name in options, f"README.md line {block.line}: no command `mrr {name}`"
        named = {re.sub(r"=.*", "", w) for w in argv[2:] if w.startswith("-") and not re.fullmatch(r"-[\d.]+", w)}
        unknown = sorted(named - options[name])
        assert unknown == [], f"README.md line {block.line}: `mrr {name}` takes no {unknown}"


# ---------------------------------------------------------------- running them
def _argv(command: str) -> tuple[list[str], bool]:
    """The process to start for ``command`` and whether it is a service (runs until stopped)."""
    background = command.endswith("&")
    argv = shlex.split(command.rstrip("&"))
    if _is_example(argv):
        return [sys.executable, *argv[1:]], background
    if not _is_mrr(argv):
        raise AssertionError(f"not an mrr command: {command!r}")
    recording = argv[1] == "record" and "--duration" not in argv
    return [sys.executable, "-m", "mrr_cli", *argv[1:]], background or argv[1] in SERVICES or recording


def _env(endpoint: str | None) -> dict[str, str]:
    env = dict(os.environ)
    env.pop("MRR_CONNECT", None)
    if endpoint is not None:
        env["MRR_CONNECT"] = endpoint  # what the demo says to export when 7447 is taken
    return env


class Terminals:
    """The services a block started, each in its own process group; stopped with Ctrl-C's signal at the end."""

    def __init__(self, cwd: Path, env: dict[str, str]) -> None:
        self.cwd, self.env = cwd, env
        self.procs: list[tuple[str, subprocess.Popen[str], Path]] = []

    def start(self, command: str) -> None:
        argv, _ = _argv(command)
        log = self.cwd / f"service{len(self.procs)}.log"
        with open(log, "w") as out:
            proc = subprocess.Popen(
                argv,
                cwd=self.cwd,
                env=self.env,
                stdout=out,
                stderr=subprocess.STDOUT,
                text=True,
                start_new_session=True,
            )
        self.procs.append((command, proc, log))
        # a user types the next command once this one has said something (a service's first log line)
        deadline = time.monotonic() + COME_UP
        while not log.read_text().strip() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)

    def run(self, command: str, line: int, retry: bool) -> str:
        """Run a client command to its end; with ``retry``, again until it succeeds or :data:`COME_UP` passes."""
        argv, _ = _argv(command)
        deadline = time.monotonic() + (COME_UP if retry else 0.0)
        while True:
            done = subprocess.run(
                argv, cwd=self.cwd, env=self.env, capture_output=True, text=True, timeout=120, check=False
            )
            if done.returncode == 0:
                return done.stdout
            if time.monotonic() >= deadline:
                raise AssertionError(
                    f"README.md line {line}: `{command}` exited {done.returncode}:\n{done.stdout}{done.stderr}"
                    + self.logs()
                )
            time.sleep(1.0)

    def check_running(self, line: int) -> None:
        for command, proc, log in self.procs:
            assert proc.poll() is None, f"README.md line {line}: `{command}` stopped ({proc.returncode}):\n" + (
                log.read_text()
            )

    def stop(self, line: int) -> None:
        """Ctrl-C in each terminal, the last started first (the router last), as a user closes them."""
        failed = []
        for command, proc, _ in reversed(self.procs):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)
            if proc.returncode not in (0, 130, -signal.SIGINT):
                failed.append(f"`{command}` ended {proc.returncode}")
        assert failed == [], f"README.md line {line}: " + "; ".join(failed) + self.logs()

    def logs(self) -> str:
        return "".join(f"\n--- {command}:\n{log.read_text()[-3000:]}" for command, _, log in self.procs)


class Demo:
    """``mrr demo`` kept up (no fault of its own, no hot-plug), its output read on a thread."""

    def __init__(self, logs: Path) -> None:
        argv = [sys.executable, "-m", "mrr_cli", "demo", "--duration", "600", "--fault-at", "900"]
        argv += ["--plug-at", "900", "--unplug-at", "900", "--no-dashboard", "--no-foxglove", "--no-live"]
        self.proc = subprocess.Popen(
            [*argv, "--logs", str(logs)],
            env=_env(None),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def wait_for(self, pattern: str, timeout: float) -> re.Match[str]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if m := re.search(pattern, line):
                    return m
            if self.proc.poll() is not None:
                break
            time.sleep(0.2)
        raise AssertionError(f"the demo never said {pattern!r}:\n" + "\n".join(self.lines))

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=10)
        self._reader.join(timeout=5)


@pytest.fixture
def demo(tmp_path: Path) -> Iterator[tuple[Demo, str | None]]:
    d = Demo(tmp_path / "demo-logs")
    try:
        endpoint = d.wait_for(r"router on (tcp/127\.0\.0\.1:(\d+))", 60)
        # the services answer once the demo shows its first view
        d.wait_for(r"^t=\s*[\d.]+ s", 90)
        yield d, None if int(endpoint.group(2)) == DEFAULT_PORT else endpoint.group(1)
    finally:
        d.stop()


def _shape(text: str) -> list[str]:
    """The lines of a command's output in the README that hold no figure (table headers), spaces collapsed."""
    return [" ".join(x.split()) for x in text.splitlines() if x.strip() and not re.search(r"\d", x)]


@pytest.mark.integration
def test_the_readme_commands_against_a_running_demo(demo: tuple[Demo, str | None], tmp_path: Path) -> None:
    running, endpoint = demo
    terminals = Terminals(tmp_path, _env(endpoint))
    try:
        for block in _of("demo"):
            if block.lang == "python":
                if endpoint is not None:
                    continue  # written for the default port (the demo fell back: 7447 is taken here)
                script = tmp_path / f"readme_line{block.line}.py"
                script.write_text(block.text)
                done = subprocess.run(
                    [sys.executable, str(script)],
                    cwd=tmp_path,
                    capture_output=True,
                    text=True,
                    timeout=120,
                    check=False,
                )
                assert done.returncode == 0, f"README.md line {block.line}:\n{done.stdout}{done.stderr}"
                continue
            shown = block.shown() if block.console else [""] * len(block.commands)
            for command, output in zip(block.commands, shown, strict=True):
                if _argv(command)[1]:
                    terminals.start(command)
                    continue
                out = terminals.run(command, block.line, retry=False)
                if block.console:
                    # the output the README shows below the command: its headers are what the command prints
                    got = " ".join(out.split())
                    for header in _shape(output):
                        assert header in got, f"README.md line {block.line}: `{command}` no longer prints {header!r}"
        time.sleep(STAYS_UP)
        terminals.check_running(0)
        assert running.proc.poll() is None, "\n".join(running.lines)
    finally:
        terminals.stop(0)


@pytest.mark.integration
@pytest.mark.parametrize("block", _of("terminals"), ids=_id)
def test_the_readme_terminals_as_written(block: Block, tmp_path: Path) -> None:
    if not port_free(DEFAULT_PORT):
        pytest.skip(f"these commands start a router on {DEFAULT_PORT}, which something here holds")
    for folder in ("examples", "configs"):  # the paths the commands name, from the repository's root
        (tmp_path / folder).symlink_to(ROOT / folder)
    terminals = Terminals(tmp_path, _env(None))
    try:
        for command in block.commands:
            if _argv(command)[1]:
                terminals.start(command)
            else:
                terminals.run(command, block.line, retry=True)
        terminals.check_running(block.line)
    finally:
        terminals.stop(block.line)
