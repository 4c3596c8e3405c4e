"""Project-wide conventions: a sorted, resolvable __all__ in every package and module."""

from __future__ import annotations

import importlib
import pkgutil

import pytest

PACKAGES = ["mrr_contract", "module_agent", "sim_bus", "supervisor", "live_view", "experiments", "mrr_cli"]


def modules() -> list[str]:
    names = []
    for pkg in PACKAGES:
        names.append(pkg)
        mod = importlib.import_module(pkg)
        # __main__ modules run when imported: they are entry points, not libraries
        names += [
            m.name for m in pkgutil.walk_packages(mod.__path__, prefix=f"{pkg}.") if not m.name.endswith("__main__")
        ]
    return names


@pytest.mark.parametrize("name", modules())
def test_all_is_sorted_and_resolves(name: str) -> None:
    mod = importlib.import_module(name)
    assert hasattr(mod, "__all__"), f"{name} has no __all__"
    assert list(mod.__all__) == sorted(mod.__all__), f"{name}.__all__ is not sorted"
    for attr in mod.__all__:
        assert getattr(mod, attr) is not None


def test_pre_commit_runs_the_checks_of_the_test_command() -> None:
    # the hooks call the tools of the dev extra, pinned, in .venv: the same the test command runs
    import tomllib
    from pathlib import Path

    import yaml

    root = Path(__file__).resolve().parents[1]
    config = yaml.safe_load((root / ".pre-commit-config.yaml").read_text())
    hooks = [h for repo in config["repos"] for h in repo["hooks"]]
    run = (root / "run").read_text()
    dev = tomllib.loads((root / "pyproject.toml").read_text())["project"]["optional-dependencies"]["dev"]
    package = {"ruff": "ruff", "mypy": "mypy", "lint-imports": "import-linter"}
    tools = {h["entry"].split()[0] for h in hooks}
    assert tools == {f".venv/bin/{name}" for name in package}
    for name, pkg in package.items():
        assert f'"$VENV/bin/{name}"' in run, name  # ./run test runs it too
        assert any(d.startswith(f"{pkg}==") for d in dev), pkg  # pinned in the dev extra
    assert "ensure_venv dev,sim" in run
