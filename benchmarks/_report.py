"""Writing one benchmark's section of docs/benchmarks.md, leaving the others as they are."""

from __future__ import annotations

import datetime as dt
import os
import platform
import re
from pathlib import Path

import numpy as np

__all__ = ["header", "machine", "publish", "verdict", "write_section"]

HEADER = "# Benchmarks\n\nWritten by `./run bench`; each section by the script it names, with its machine and date.\n"


def write_section(path: Path, name: str, lines: list[str]) -> None:
    """Replace (or append) the section between ``<!-- name -->`` markers."""
    begin, end = f"<!-- {name} -->", f"<!-- /{name} -->"
    block = "\n".join([begin, *lines, end])
    text = path.read_text(encoding="utf-8") if path.exists() else HEADER
    pattern = re.compile(re.escape(begin) + ".*?" + re.escape(end), re.S)
    text = pattern.sub(lambda _m: block, text) if pattern.search(text) else text.rstrip("\n") + "\n\n" + block + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")


def machine() -> str:
    """CPU, cores, OS, Python and numpy of this machine."""
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, Python {platform.python_version()}, numpy {np.__version__}"


def verdict(ok: bool) -> str:
    return "met" if ok else "**not met**"


def header(title: str, script: str, quick: bool) -> list[str]:
    """A section's title, machine, date and the command that wrote it."""
    when = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    return [
        f"## {title} (`benchmarks/{script}`)",
        "",
        f"Machine: {machine()}.  ",
        f"Date: {when}. Command: `./run bench` (`python benchmarks/{script}{' --quick' if quick else ''}`).",
        "",
    ]


def publish(out: str | Path, name: str, lines: list[str]) -> None:
    """Write the section into ``out`` and show it."""
    write_section(Path(out), name, lines)
    print("\n".join(lines))
