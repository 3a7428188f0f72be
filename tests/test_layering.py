"""The import rules of docs/architecture.md, checked on the source (every import statement,
those inside functions included; only ``if TYPE_CHECKING:`` imports, which never run, are left
out): each package imports only the layers below it, the motion sub-package needs no torch or
gymnasium, and no two modules import each other."""
from __future__ import annotations

import ast
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("bodies", "controller", "evo_design")

# (layer, module-name prefixes it holds), lowest first; a module belongs to the first layer one
# of whose prefixes it starts with, and may import its own layer and every layer before it.
LAYERS = (
    ("bodies", ("bodies",)),
    ("controller.motion", ("controller.motion",)),
    ("controller.sim", ("controller.sim",)),
    ("controller", ("controller",)),   # the frozen controller: policy, checkpoint, rollouts
    ("controller.train", ("controller.train",)),
    ("evo_design", ("evo_design",)),
)
# imports a layer may not make although they lie below it
FORBIDDEN = {
    "evo_design": ("controller.train",),          # the search judges with a frozen controller
}
# third-party packages a layer may not import directly
FORBIDDEN_LIBRARIES = {
    "bodies": ("gymnasium",),                      # (Anny, the body model, is a torch model)
    "controller.motion": ("torch", "gymnasium"),
    "controller.sim": ("torch",),
}
# inside evo_design: the CLI sits on top; the two search methods share evo_design.search.common;
# the amortised design model uses the search's space, never the other way
EVO_RULES = (
    # nothing outside the CLI package (evo_design.cli and evo_design.cli.*) imports any of it
    ("evo_design.cli", None),
    ("evo_design.search.cma", "evo_design.search.ppo"),
    ("evo_design.search.ppo", "evo_design.search.cma"),
    # the design model sits on the search's space, never under a search method
    *(("evo_design.amortised", f"evo_design.search.{m}")
      for m in ("common", "cma", "ppo", "map_elites", "parsimony")),
)


def _layer_of(module: str) -> int:
    """The most specific layer whose prefix ``module`` starts with."""
    best, best_len = None, -1
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best_len:
                best, best_len = i, len(p)
    if best is None:
        raise ValueError(f"{module} is in no layer")
    return best


def module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports_of(root: Path, path: Path) -> list[tuple[int, str]]:
    """(line, imported module) for every import statement in ``path``, relative ones resolved;
    ``from pkg import name`` counts as importing ``pkg.name`` where that is a module."""
    name = module_name(root, path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    tree = ast.parse(path.read_text(), str(path))
    typing_only = {id(n) for block in ast.walk(tree) if _is_type_checking_block(block)
                   for stmt in block.body for n in ast.walk(stmt)}
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            out.append((node.lineno, target))
            for a in node.names:
                sub = f"{target}.{a.name}"
                if (root / Path(*sub.split(".")).with_suffix(".py")).is_file() or \
                        (root / Path(*sub.split(".")) / "__init__.py").is_file():
                    out.append((node.lineno, sub))
    return out


def _is_type_checking_block(node: ast.AST) -> bool:
    """``if TYPE_CHECKING:`` (or ``typing.TYPE_CHECKING``): imports for annotations only, which
    never run, so they make no dependency."""
    if not isinstance(node, ast.If):
        return False
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or \
        (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def check_layering(root: Path) -> list[str]:
    """Every broken import rule under ``root`` (a folder holding the three packages), as
    'file:line: message'; empty when the tree keeps them all."""
    problems: list[str] = []
    graph: dict[str, set[str]] = {}
    files = sorted(p for pkg in PACKAGES if (root / pkg).is_dir() for p in (root / pkg).rglob("*.py"))
    for path in files:
        me = module_name(root, path)
        mine = _layer_of(me)
        layer_name = LAYERS[mine][0]
        graph.setdefault(me, set())
        where = path.relative_to(root)
        for line, target in imports_of(root, path):
            top = target.split(".")[0]
            if top not in PACKAGES:
                if top in FORBIDDEN_LIBRARIES.get(layer_name, ()):
                    problems.append(f"{where}:{line}: {layer_name} may not import {top}")
                continue
            if target != me:
                graph[me].add(target)
            theirs = _layer_of(target)
            if theirs > mine:
                problems.append(f"{where}:{line}: {me} ({layer_name}) imports {target} "
                                f"({LAYERS[theirs][0]}), a layer above it")
            for banned in FORBIDDEN.get(layer_name, ()):
                if target == banned or target.startswith(banned + "."):
                    problems.append(f"{where}:{line}: {me} may not import {target}")
            for banned, importer in EVO_RULES:
                if (target == banned or target.startswith(banned + ".")) and \
                        not (me == banned or me.startswith(banned + ".")) and \
                        (importer is None or me == importer):
                    problems.append(f"{where}:{line}: {me} may not import {target}")
    problems += [f"import cycle: {' -> '.join(c)}" for c in _cycles(graph)]
    return problems


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each as a path.
    A package importing its own submodule from ``__init__`` and back is still a cycle."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp) + [sorted(comp)[0]])

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_tree_keeps_the_import_rules():
    assert check_layering(ROOT) == []


def test_every_module_is_in_a_layer():
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            _layer_of(module_name(ROOT, path))


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(textwrap.dedent(text))
    for pkg in ("bodies", "controller", "controller/motion", "controller/sim", "controller/train",
                "evo_design", "evo_design/search", "evo_design/cli"):
        (tmp_path / pkg).mkdir(parents=True, exist_ok=True)
        (tmp_path / pkg / "__init__.py").touch()
    return tmp_path


def test_the_check_finds_a_forbidden_import(tmp_path):
    root = _tree(tmp_path, {
        "bodies/design.py": "x = 1\n",
        "controller/motion/clip.py": "from bodies import design\n",
        "controller/sim/env.py": "from controller.motion import clip\n",
        # a motion module reaching up into the simulation, inside a function
        "controller/motion/library.py": "def f():\n    from controller.sim.env import X\n",
        "controller/motion/render.py": "import torch\n",
        "controller/checkpoint.py": "from controller.sim import env\n",
        "controller/train/ppo.py": "from controller import checkpoint\n",
        "evo_design/evaluator.py": "from controller.train.ppo import Trainer\n",
        "evo_design/search/cma.py": "from evo_design.search.ppo import PpoConfig\n",
        "evo_design/search/ppo.py": "from evo_design.evaluator import E\n",
        "evo_design/report.py": "import evo_design.cli\n",
        # a CLI module reaching into the package, and the CLI's modules importing each other
        "evo_design/targets.py": "def f():\n    from evo_design.cli.errors import OptionError\n",
        "evo_design/cli/errors.py": "x = 1\n",
        "evo_design/cli/search_cmd.py": "from evo_design.cli.errors import x\n",
        "evo_design/cli/parser.py": "from evo_design.cli import search_cmd\n",
    })
    problems = check_layering(root)
    text = "\n".join(problems)
    assert "controller/motion/library.py:2: controller.motion.library (controller.motion) imports " \
           "controller.sim.env (controller.sim), a layer above it" in text
    assert "controller/motion/render.py:1: controller.motion may not import torch" in text
    assert "evo_design/evaluator.py:1: evo_design.evaluator may not import controller.train.ppo" in text
    assert "evo_design.search.cma may not import evo_design.search.ppo" in text
    assert "evo_design.report may not import evo_design.cli" in text
    assert "evo_design/targets.py:2: evo_design.targets may not import evo_design.cli.errors" in text
    assert "evo_design.cli.search_cmd may not" not in text and "evo_design.cli.parser may not" not in text
    assert len(problems) == 6, text


def test_the_check_finds_modules_that_import_each_other(tmp_path):
    root = _tree(tmp_path, {
        "controller/checkpoint.py": "from controller.policy import Net\n",
        # the other direction hidden inside a function, as checkpoint and ppo once were
        "controller/policy.py": "def load():\n    from controller.checkpoint import Controller\n",
        # an annotation-only import back is no dependency
        "evo_design/objectives.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                                    "    from evo_design.evaluator import PairResult\n",
        "evo_design/evaluator.py": "from evo_design.objectives import OBJECTIVES\n",
    })
    assert check_layering(root) == [
        "import cycle: controller.checkpoint -> controller.policy -> controller.checkpoint"]
