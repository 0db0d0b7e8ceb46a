"""The import directions of docs/architecture.md, held: no circle inside a package, and the boundaries
between the packages (twin never imports torch; monitor never imports pybullet or twin)."""

from __future__ import annotations

import pkgutil
import subprocess
import sys
from pathlib import Path

import grimp
import pytest

import monitor.labels
import twin.labels

PACKAGES = ("twin", "monitor", "policies")
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def graph() -> grimp.ImportGraph:
    return grimp.build_graph(*PACKAGES, include_external_packages=True, exclude_type_checking_imports=True)


def _circles(graph: grimp.ImportGraph, package: str) -> list[str]:
    """Each import inside `package` that the imported module imports back, with the way back."""
    found = []
    for importer in sorted(m for m in graph.modules if m.split(".")[0] == package):
        for imported in sorted(graph.find_modules_directly_imported_by(importer)):
            if imported.split(".")[0] == package and graph.chain_exists(importer=imported, imported=importer):
                back = " -> ".join(graph.find_shortest_chain(importer=imported, imported=importer))
                found.append(f"{importer} -> {imported}, and back: {back}")
    return found


@pytest.mark.parametrize("package", PACKAGES)
def test_no_import_circle_inside_a_package(graph, package):
    assert _circles(graph, package) == []


@pytest.mark.parametrize(
    ("importer", "forbidden"),
    [
        ("twin", "torch"),
        ("twin", "monitor"),
        ("twin", "policies"),
        ("monitor", "pybullet"),
        ("monitor", "pybullet_utils"),
        ("monitor", "twin"),
        ("monitor", "policies"),
    ],
)
def test_package_boundaries(graph, importer, forbidden):
    offenders = sorted(
        m for m in graph.find_modules_that_directly_import(forbidden) if m.split(".")[0] == importer
    ) + sorted(
        f"{m} (via {graph.find_shortest_chain(importer=m, imported=forbidden)})"
        for m in graph.modules
        if m.split(".")[0] == importer and forbidden in PACKAGES and graph.chain_exists(importer=m, imported=forbidden)
    )
    assert offenders == []


def test_pybullet_is_imported_only_through_twin_bullet(graph):
    direct = graph.find_modules_that_directly_import("pybullet") | graph.find_modules_that_directly_import(
        "pybullet_utils"
    )
    assert direct == {"twin.bullet"}


@pytest.mark.parametrize("leaf", ["twin.labels", "twin.fileio", "twin.targets", "twin.audio.synth"])
def test_leaf_modules_import_no_simulator(graph, leaf):
    """The leaves below the simulator (labels, file writes, perceived targets, sound synthesis) stay light."""
    imported = graph.find_upstream_modules(leaf)
    assert "twin.bullet" not in imported and "pybullet" not in imported


def test_the_pybullet_gateway_imports_nothing_of_the_twin(graph):
    assert not {m for m in graph.find_upstream_modules("twin.bullet") if m.split(".")[0] == "twin"}


def _loaded_after_importing(package: str) -> set[str]:
    """Top-level modules loaded by a fresh interpreter that imports every module of `package`."""
    names = [m.name for m in pkgutil.walk_packages([str(REPO / package)], prefix=f"{package}.")]
    code = "import sys\n" + "".join(f"import {n}\n" for n in names) + "print(' '.join(sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    return {name.split(".")[0] for name in out.stdout.split()}


@pytest.mark.slow
def test_importing_all_of_twin_loads_no_torch():
    assert "torch" not in _loaded_after_importing("twin")


@pytest.mark.slow
def test_importing_all_of_monitor_loads_no_simulator():
    loaded = _loaded_after_importing("monitor")
    assert not loaded & {"pybullet", "pybullet_utils", "twin", "policies"}


def test_twin_labels_is_cheap():
    out = subprocess.run(
        [sys.executable, "-c", "import sys, twin.labels; print(' '.join(sys.modules))"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    )
    assert not {"pybullet", "numpy"} & {name.split(".")[0] for name in out.stdout.split()}


def test_the_two_packages_share_the_paper_vocabulary():
    assert monitor.labels.ACTIONS == twin.labels.ACTIONS
    assert monitor.labels.CLASSES == twin.labels.LABELS
    assert monitor.labels.FAILURES == twin.labels.FAILURES
