"""Layer rules: which of our packages may import what.

The rules and their reasons are described in docs/architecture.md, "Layer rules"; this module holds the code
to them. It reads every ``.py`` file of each package with ``ast`` (nothing is imported), collects every
import (absolute and relative, at module level or inside functions, ``TYPE_CHECKING`` blocks included) and
checks it against ``RULES``. A failure names the file, the line, the import and the rule it breaks.

1. ``companion.coverage`` is pure: the standard library, numpy, shapely and itself, plus the libraries in
   ``COVERAGE_LIBRARIES`` / ``COVERAGE_FILE_EXCEPTIONS`` (each with its reason).
2. ``mesh`` imports nothing of ours (no companion, gimbal, sitl_mock, tests, bench).
3. ``sitl_mock`` imports nothing of ours.
4. ``gimbal`` is a library: of ours only itself and ``companion.coverage`` (pure mathematics); never
   ``companion.vehicle``. Its errors and the Protocol of the link it needs are its own (gimbal/errors.py,
   gimbal/link.py); the vehicle link's errors subclass them.
5. ``companion.record`` does not reach into ``companion.sim``'s private names.
6. No package imports a leading-underscore name (module or attribute) from another package. The tests are
   not held to this one: they test private helpers on purpose.
7. Each other package imports, of ours, only what ``MAY_IMPORT`` lists (the "may import" column of
   docs/architecture.md's table of layers).
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: our top-level packages and folders: what "imports nothing of ours" means
OURS = frozenset({"companion", "gimbal", "mesh", "sitl_mock", "tests", "bench"})
#: the packages the rules walk (rule 6 walks them all)
PACKAGES = ("companion", "gimbal", "mesh", "sitl_mock")
STDLIB = frozenset(sys.stdlib_module_names)

#: third-party libraries companion.coverage may import anywhere, and why each is pure
COVERAGE_LIBRARIES = {
    "numpy": "the mathematics",
    "shapely": "polygons: footprints, cells, regions",
    "contourpy": "marching squares tracing a smooth density's area of interest (density.py): an algorithm "
    "on arrays, no I/O or state",
    "pymap3d": "geodesy, GeoJSON longitude/latitude to the swarm frame (density_files.py): pure arithmetic",
}
#: (file, module) pairs allowed beyond those, and why
COVERAGE_FILE_EXCEPTIONS = {
    ("companion/coverage/density_files.py", "matplotlib.image"): "the PNG decoder of a raster density map, "
    "imported only when a .png map is read: the engine never loads matplotlib",
}


#: the other packages: what each may import of ours besides itself (a package, or one module of it)
MAY_IMPORT = {
    # implements gimbal's link Protocol: VehicleLinkError / CommandError subclass gimbal.errors' link errors
    "companion.vehicle": ("gimbal.errors",),
    "companion.node": ("companion.coverage", "companion.vehicle", "gimbal", "mesh", "companion.record"),
    "companion.operator": ("companion.coverage", "mesh"),
    # companion.record.format: the sim reads the companions' flight records
    "companion.sim": ("companion.coverage", "mesh", "gimbal.mapping", "sitl_mock.control", "companion.record"),
    # public names only (rule 5): SimResult, write_figures
    "companion.record": ("companion.coverage", "companion.sim"),
}


@dataclass(frozen=True)
class Import:
    """One imported name: ``import module`` (``name`` None) or ``from module import name``."""

    path: str  # relative to the repository, with "/"
    line: int
    package: str  # the importing file's package, dotted
    module: str  # absolute, dotted (relative imports resolved)
    name: str | None

    @property
    def target(self) -> str:
        return self.module if self.name is None else f"{self.module}.{self.name}"

    def reaches(self, package: str) -> bool:
        """The import reaches into ``package`` (the module, or a submodule imported by name)."""
        return any(m == package or m.startswith(package + ".") for m in (self.module, self.target))

    @property
    def top(self) -> str:
        return self.module.split(".")[0]

    def __str__(self) -> str:
        return f"import {self.module}" if self.name is None else f"from {self.module} import {self.name}"


def module_of(path: Path) -> tuple[str, str]:
    """(module, package) of a file under ROOT, dotted."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
        return ".".join(parts), ".".join(parts)
    return ".".join(parts), ".".join(parts[:-1])


def imports_in(source: str, path: str, package: str) -> list[Import]:
    """Every import in ``source`` (a file of ``package``), wherever it sits in the file."""
    found = []
    for node in ast.walk(ast.parse(source, path)):
        if isinstance(node, ast.Import):
            found += [Import(path, node.lineno, package, alias.name, None) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            found += [Import(path, node.lineno, package, module, alias.name) for alias in node.names]
    return found


def imports_of_package(package: str) -> list[Import]:
    files = sorted((ROOT / package.replace(".", "/")).rglob("*.py"))
    assert files, f"no Python files in {package}: has it moved? (update tests/test_layers.py)"
    found = []
    for file in files:
        _, pkg = module_of(file)
        found += imports_in(file.read_text(encoding="utf-8"), file.relative_to(ROOT).as_posix(), pkg)
    return found


def is_private(part: str) -> bool:
    return part.startswith("_") and not (part.startswith("__") and part.endswith("__"))


def package_of_module(module: str) -> str:
    """The package a dotted module lives in: itself if it is a package (a directory), else its parent."""
    return module if (ROOT / module.replace(".", "/")).is_dir() else module.rpartition(".")[0]


# ---- the rules: each returns why an import breaks it, or None ---------------------------------------------


def coverage_is_pure(imp: Import) -> str | None:
    if imp.reaches("companion.coverage") or imp.top in STDLIB or imp.top in COVERAGE_LIBRARIES:
        return None
    if (imp.path, imp.module) in COVERAGE_FILE_EXCEPTIONS:
        return None
    return (f"{imp.module} is neither the standard library, {', '.join(sorted(COVERAGE_LIBRARIES))} nor "
            "companion.coverage itself")


def nothing_of_ours(own: str) -> Callable[[Import], str | None]:
    def check(imp: Import) -> str | None:
        if imp.top in OURS and not imp.reaches(own):
            return f"{imp.target} is one of our packages"
        return None

    return check


def gimbal_is_a_library(imp: Import) -> str | None:
    if imp.top not in OURS or imp.reaches("gimbal") or imp.reaches("companion.coverage"):
        return None
    return f"{imp.target} is neither gimbal nor companion.coverage"


def private_parts_across_packages(imp: Import) -> str | None:
    parts = imp.target.split(".")
    if not any(is_private(p) for p in parts):
        return None
    owner = package_of_module(imp.module)
    if owner == imp.package:
        return None
    return f"{imp.target} is private to {owner}"


def record_keeps_out_of_sim_privates(imp: Import) -> str | None:
    if imp.reaches("companion.sim") and any(is_private(p) for p in imp.target.split(".")):
        return f"{imp.target} is private to companion.sim"
    return None


def only_what_the_table_lists(own: str) -> Callable[[Import], str | None]:
    allowed = MAY_IMPORT[own]

    def check(imp: Import) -> str | None:
        if imp.top not in OURS or imp.reaches(own) or any(imp.reaches(a) for a in allowed):
            return None
        return f"{imp.target} is not among what {own} may import: {', '.join(allowed) or 'nothing of ours'}"

    return check


@dataclass(frozen=True)
class Rule:
    name: str
    packages: tuple[str, ...]
    check: Callable[[Import], str | None]


RULES = (
    Rule("companion.coverage is pure", ("companion/coverage",), coverage_is_pure),
    Rule("mesh imports nothing of ours", ("mesh",), nothing_of_ours("mesh")),
    Rule("sitl_mock imports nothing of ours", ("sitl_mock",), nothing_of_ours("sitl_mock")),
    Rule("gimbal is a library (no companion.vehicle)", ("gimbal",), gimbal_is_a_library),
    Rule("companion.record does not reach into companion.sim's private names", ("companion/record",),
         record_keeps_out_of_sim_privates),
    Rule("no package imports another package's private names", PACKAGES, private_parts_across_packages),
    *(Rule(f"{own} imports only what the table of layers lists", (own.replace(".", "/"),),
           only_what_the_table_lists(own)) for own in MAY_IMPORT),
)


def violations(rule: Rule, imports: list[Import]) -> list[str]:
    out = []
    for imp in imports:
        why = rule.check(imp)
        if why is not None:
            out.append(f"{imp.path}:{imp.line}: `{imp}` breaks layer rule '{rule.name}': {why}")
    return out


@pytest.mark.parametrize("rule", RULES, ids=[r.name for r in RULES])
def test_layer_rule(rule: Rule) -> None:
    imports = [imp for package in rule.packages for imp in imports_of_package(package.replace("/", "."))]
    broken = violations(rule, imports)
    assert not broken, "\n" + "\n".join(broken) + "\n(the rules: docs/architecture.md, 'Layer rules')"


# ---- the checker itself ------------------------------------------------------------------------------------

SAMPLE = """
import os
from . import keys
from .. import coverage
from ..sim import _private_helper

def later():
    import companion.vehicle.errors
    from companion import vehicle
"""


def rule_named(start: str) -> Rule:
    return next(r for r in RULES if r.name.startswith(start))


def test_the_checker_sees_relative_and_function_level_imports() -> None:
    imports = imports_in(SAMPLE, "companion/record/sample.py", "companion.record")
    assert [(i.line, str(i)) for i in imports] == [
        (2, "import os"),
        (3, "from companion.record import keys"),
        (4, "from companion import coverage"),
        (5, "from companion.sim import _private_helper"),
        (8, "import companion.vehicle.errors"),
        (9, "from companion import vehicle"),
    ]
    assert violations(rule_named("companion.record"), imports) == [
        "companion/record/sample.py:5: `from companion.sim import _private_helper` breaks layer rule "
        "'companion.record does not reach into companion.sim's private names': "
        "companion.sim._private_helper is private to companion.sim"
    ]
    gimbal = [Import("gimbal/x.py", i.line, "gimbal", i.module, i.name) for i in imports]
    assert [v.split(":")[1] for v in violations(rule_named("gimbal"), gimbal)] == ["3", "5", "8", "9"]
    assert [v.split(":")[1] for v in violations(rule_named("companion.coverage"), gimbal)] == ["3", "5", "8", "9"]


def test_every_rule_walks_real_files() -> None:
    for rule in RULES:
        for package in rule.packages:
            assert imports_of_package(package.replace("/", ".")), f"{rule.name}: {package} has no imports"
