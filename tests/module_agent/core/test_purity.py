"""The detector core imports only numpy (and the dependency-free error module)."""

from __future__ import annotations

import json
import subprocess
import sys

FORBIDDEN = ("zenoh", "msgpack", "pydantic", "yaml", "matplotlib", "pinocchio")


def test_core_imports_only_numpy() -> None:
    code = (
        "import sys, json; import module_agent.core; "
        f"print(json.dumps([m for m in {FORBIDDEN!r} "
        "if m in sys.modules or any(k.startswith(m + '.') for k in sys.modules)]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == []


def test_purity_check_would_notice_an_import() -> None:
    # the check above is not vacuous: the same probe sees pydantic once the config layer is imported
    code = "import sys; import mrr_contract.config; print('pydantic' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"
