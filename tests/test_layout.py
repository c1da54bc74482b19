"""The product stands apart from the lab: what it imports, what it ships, what it lists."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "glaredet"
PRODUCT_COMMANDS = {
    "data", "represent", "demo", "detect", "video", "eval", "export", "ensemble", "train",
    "bag", "fleet", "fleet-summary", "serve", "fit-checks",
}  # fmt: skip


def _imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def test_nothing_in_the_product_imports_the_lab():
    for f in sorted(PACKAGE.rglob("*.py")):
        lab = {m for m in _imported_modules(f) if m == "lab" or m.startswith("lab.")}
        assert not lab, f"{f.relative_to(ROOT)} imports {sorted(lab)}"


def test_importing_the_detector_loads_neither_torch_nor_the_lab():
    code = (
        "import sys, glaredet.detector\n"
        "print(sorted(m for m in ('torch', 'lab') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_the_command_lists_only_product_subcommands(capsys):
    from glaredet.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert set(sub.choices) == PRODUCT_COMMANDS


@pytest.mark.slow
def test_the_wheel_holds_the_product_alone(tmp_path):
    """Built from this tree, the wheel has no lab, no tests and at most 12 MB of weights."""
    uv = shutil.which("uv", path=str(Path(sys.executable).parent)) or shutil.which("uv")
    if uv is None:
        pytest.skip("uv not found (make installs it into .venv)")
    out = subprocess.run(
        [uv, "build", "--wheel", "--out-dir", str(tmp_path), str(ROOT)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    (wheel,) = tmp_path.glob("glaredet-*.whl")
    with zipfile.ZipFile(wheel) as z:
        infos = z.infolist()
    tops = {i.filename.split("/")[0] for i in infos}
    assert tops <= {"glaredet", f"glaredet-{wheel.name.split('-')[1]}.dist-info"}, tops
    names = [i.filename for i in infos]
    assert "glaredet/recipes/default.json" in names and "glaredet/cli/__init__.py" in names
    assert "glaredet/serve/page.html" in names  # the page glaredet serve serves
    assert not [n for n in names if "experiments" in n or "studies" in n or "/tests/" in n]
    weights = sum(i.file_size for i in infos if i.filename.startswith("glaredet/weights/"))
    assert 0 < weights <= 12_000_000
