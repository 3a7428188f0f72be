"""A search's saved state (``evo_design.search.common``): corrupt and foreign files are refused
naming the file, and states pickled when the search classes lived in other modules still
resume, ending where an uninterrupted search does."""
import pickle
import re
import shutil
import sys
import types

import numpy as np
import pytest

import fault_hooks
from bodies import FIELDS, Design

WALK_STEPS = 37          # the built-in walk: 38 frames


@pytest.fixture(scope="module")
def walk():
    from controller.motion.library import MotionLibrary
    lib, _ = MotionLibrary.load(None)
    return [lib["humanoid3d_walk"]]


def _evaluator(ckpt, out):
    from evo_design.evaluator import Evaluator, EvaluatorConfig, ResultStore
    return Evaluator(EvaluatorConfig(checkpoint=str(ckpt), jobs=1),
                     store=ResultStore(out / "pairs.jsonl"))


def _pickle_under(obj, monkeypatch, places: dict) -> bytes:
    """``obj`` pickled with each class in ``places`` recorded under the module path given
    there (registered in ``sys.modules`` only while pickling), as an older layout wrote it."""
    with monkeypatch.context() as m:
        for cls, module_name in places.items():
            module = sys.modules.get(module_name) or types.ModuleType(module_name)
            m.setitem(sys.modules, module_name, module)
            m.setattr(module, cls.__name__, cls, raising=False)
            m.setattr(cls, "__module__", module_name)
        data = pickle.dumps(obj)
    for module_name in places.values():
        assert module_name.encode() in data
    return data


def _rewrite_state(path, monkeypatch, places: dict) -> None:
    with open(path, "rb") as fh:
        state = pickle.load(fh)
    data = _pickle_under(state, monkeypatch, places)
    assert b"evo_design.search.common" not in data
    path.write_bytes(data)


def _search(method, ckpt, clips, out, *, budget, resume=False, kill_after=None):
    """A small seeded search of ``method`` (cma: popsize 4; ppo: batches of 4), resumable."""
    from evo_design.search.cma import CmaConfig, cma_search
    from evo_design.search.ppo import PpoConfig, ppo_search
    run, config = {
        "cma": (cma_search, CmaConfig(budget=budget, popsize=4, seed=3, symmetric=True,
                                      preset="free")),
        "ppo": (ppo_search, PpoConfig(budget=budget, batch_size=4, seed=5, symmetric=True,
                                      preset="free")),
    }[method]
    _seen, on_result = fault_hooks.kill_after(kill_after)
    ev = _evaluator(ckpt, out)
    result = run(clips, evaluator=ev, config=config, state_path=out / "state.pkl", resume=resume,
                 on_result=on_result)
    return result, ev


def test_a_cma_state_pickled_under_an_old_module_resumes(tiny_controller, walk, tmp_path,
                                                         monkeypatch):
    from evo_design.search.common import Evaluation
    budget = WALK_STEPS * (1 + 4 * 2)                  # the base design and two generations
    whole, _ = _search("cma", tiny_controller, walk, tmp_path / "whole", budget=budget)
    with pytest.raises(fault_hooks.Kill):               # killed in the second generation
        _search("cma", tiny_controller, walk, tmp_path / "cut", budget=budget, kill_after=7)
    for old in ("evo_design.cma_search", "evo_design.search.cma"):
        folder = tmp_path / old
        shutil.copytree(tmp_path / "cut", folder)
        _rewrite_state(folder / "state.pkl", monkeypatch, {Evaluation: old})
        resumed, ev = _search("cma", tiny_controller, walk, folder, budget=budget, resume=True)
        assert ev.evaluations == 9 - 7, old             # nothing finished ran again
        assert all(type(e) is Evaluation for e in resumed.history)
        assert [e.objective for e in resumed.history] == [e.objective for e in whole.history]
        assert [e.x for e in resumed.history] == [e.x for e in whole.history]
        assert resumed.best == whole.best and resumed.generations == whole.generations == 2


def test_a_ppo_state_pickled_under_an_old_module_resumes(tiny_controller, walk, tmp_path,
                                                         monkeypatch):
    from evo_design.search.common import Evaluation
    from evo_design.search.ppo import DesignBatch
    budget = WALK_STEPS * (1 + 2 * 5)          # the base design, two batches of 4 + their means
    whole, _ = _search("ppo", tiny_controller, walk, tmp_path / "whole", budget=budget)
    with pytest.raises(fault_hooks.Kill):       # killed in the second batch: one is pending
        _search("ppo", tiny_controller, walk, tmp_path / "cut", budget=budget, kill_after=8)
    layouts = ({Evaluation: "evo_design.cma_search", DesignBatch: "evo_design.design_ppo"},
               {Evaluation: "evo_design.search.ppo", DesignBatch: "evo_design.design_ppo"},
               {Evaluation: "evo_design.search.cma", DesignBatch: "evo_design.search.ppo"})
    for k, places in enumerate(layouts):
        folder = tmp_path / f"old{k}"
        shutil.copytree(tmp_path / "cut", folder)
        _rewrite_state(folder / "state.pkl", monkeypatch, places)
        resumed, ev = _search("ppo", tiny_controller, walk, folder, budget=budget, resume=True)
        assert ev.evaluations == 11 - 8, places
        assert [e.objective for e in resumed.history] == [e.objective for e in whole.history]
        assert [e.x for e in resumed.history] == [e.x for e in whole.history]
        assert resumed.best == whole.best and resumed.mean_design == whole.mean_design


def test_a_corrupt_or_foreign_state_file_is_refused_naming_it(tmp_path, monkeypatch):
    from evo_design.search.cma import STATE_FORMAT, CmaConfig
    from evo_design.search.common import SearchStateError, load_state

    class Elsewhere:                 # a class of a module this process does not have
        pass
    Elsewhere.__qualname__ = "Elsewhere"

    foreign = _pickle_under({"format": STATE_FORMAT, "x": Elsewhere()}, monkeypatch,
                            {Elsewhere: "no_such_states_module"})
    files = {"empty.pkl": (b"", "not a readable search state"),
             "cut.pkl": (pickle.dumps({"format": STATE_FORMAT, "history": list(range(50))})[:40],
                         "not a readable search state"),
             "noise.pkl": (bytes(range(256)) * 4, "not a readable search state"),
             "module.pkl": (foreign, "refused: the search state would load "
                            "no_such_states_module.Elsewhere"),
             "list.pkl": (pickle.dumps([1, 2, 3]), "not an evo-design CMA-ES search state"),
             "other.pkl": (pickle.dumps({"format": "evo-design ppo state 1"}),
                           "not an evo-design CMA-ES search state")}
    for name, (data, message) in files.items():
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(SearchStateError, match=f"{path}: {message}"):
            load_state(path, fmt=STATE_FORMAT, kind="CMA-ES", config=CmaConfig(), clips=[],
                       checkpoint="x")
    with pytest.raises(SearchStateError, match="missing.pkl: not a readable search state"):
        load_state(tmp_path / "missing.pkl", fmt=STATE_FORMAT, kind="CMA-ES", config=CmaConfig(),
                   clips=[], checkpoint="x")


def test_the_search_space_fixes_fields_and_ties_sides():
    from bodies.design import SYMMETRIC_KEYS
    from evo_design.search.common import SearchSpace, design_from_x
    rng = np.random.default_rng(0)
    for symmetric in (False, True):
        plain = SearchSpace(symmetric=symmetric)
        n = len(SYMMETRIC_KEYS) if symmetric else len(FIELDS)
        assert plain.dimension == n
        np.testing.assert_allclose(plain.x0(), Design.default().normalized(symmetric=symmetric))
        x = rng.uniform(-1, 1, n)
        assert plain.design(x) == Design.from_normalized(x, symmetric=symmetric, clip=True)
        assert design_from_x(x, symmetric) == plain.design(x)
    space = SearchSpace(symmetric=True, fixed=(("beta.gender", 1.0), ("gear.L_Hip", 2.0),
                                               ("height", 0.9)))
    assert space.dimension == len(SYMMETRIC_KEYS) - 3
    start = space.design(space.x0())
    assert start == Design.default().with_values({"beta.gender": 1.0, "gear.all": 1.0,
                                                   "gear.L_Hip": 2.0, "gear.R_Hip": 2.0,
                                                   "height": 0.9})
    for _ in range(5):
        d = space.design(rng.uniform(-3, 3, space.dimension))     # clamped into the bounds
        assert d["beta.gender"] == 1.0 and d["height"] == 0.9
        assert d["gear.L_Hip"] == d["gear.R_Hip"] == 2.0
        assert d.is_symmetric()


def test_fixed_fields_are_checked():
    from bodies.design import DesignError
    from evo_design.search.cma import CmaConfig
    assert CmaConfig(fixed={"weight": 1.2, "beta.gender": 0.0}).fixed == (
        ("beta.gender", 0.0), ("weight", 1.2))
    with pytest.raises(DesignError, match="no_such"):
        CmaConfig(fixed=(("no_such.field", 1.0),))
    with pytest.raises(DesignError, match="height"):
        CmaConfig(fixed=(("height", 50.0),))


def test_a_search_starts_from_its_init_design():
    from bodies import DesignError
    from evo_design.search.cma import CmaConfig
    from evo_design.search.common import SearchSpace
    from evo_design.search.ppo import PpoConfig
    start = Design.default().with_values({"height": 0.9, "size.L_Elbow": 1.2, "size.R_Elbow": 1.1,
                                          "gear.all": 1.5})
    init = tuple(start.as_flat().items())
    free = SearchSpace.of(CmaConfig(symmetric=False, preset="free", init=init))
    got = free.design(free.x0()).as_flat()      # through the normalised coordinates: to rounding
    assert all(got[k] == pytest.approx(v, rel=1e-12, abs=1e-12) for k, v in init)
    sym = SearchSpace.of(CmaConfig(symmetric=True, preset="free", init=init,
                                   fixed=(("gear.L_Knee", 2.0),)))
    d = sym.design(sym.x0())            # the left side mirrored, the fixed field kept
    assert d["size.R_Elbow"] == pytest.approx(1.2) and d["height"] == pytest.approx(0.9)
    assert d["gear.L_Knee"] == d["gear.R_Knee"] == 2.0 and d["gear.L_Hip"] == pytest.approx(1.5)
    human = SearchSpace.of(PpoConfig(symmetric=True, preset="human", init=init))
    assert human.design(human.x0())["size.L_Elbow"] == pytest.approx(1.2)
    assert np.all(np.abs(human.x0()) <= 1.0)
    with pytest.raises(DesignError, match="height"):
        CmaConfig(init=(("height", 9.0),))


def test_a_start_on_a_bound_of_the_space_is_a_start_cma_takes():
    """Every field of an init design on its preset bound (low or high): the normalised start
    comes back on [-1, 1] (the round trip alone lands up to 2e-16 past it), and CMA-ES builds
    from it (cma refuses a mean outside its bounds)."""
    import warnings
    from evo_design.presets import preset_named
    from evo_design.search.cma import CmaConfig
    from evo_design.search.common import SearchSpace
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import cma
    preset = preset_named("human")
    from bodies import FIELDS
    for side in (0, 1):
        values = {f.key: preset.field_range(f.key)[side] for f in FIELDS}
        init = tuple(Design.default().with_values(values).as_flat().items())
        space = SearchSpace.of(CmaConfig(symmetric=True, preset="human", init=init))
        x0 = space.x0()
        assert np.all(np.abs(x0) <= 1.0) and np.abs(x0).max() == pytest.approx(1.0)
        cma.CMAEvolutionStrategy(x0, 0.3, {"bounds": [-1.0, 1.0], "seed": 1, "verbose": -9})


class _RunsACommand:
    """Unpickling this runs ``touch MARKER`` (through ``os.system``)."""

    def __init__(self, marker) -> None:
        self.marker = marker

    def __reduce__(self):
        import os
        return os.system, (f"touch {self.marker}",)


class _Reduces:
    """Pickles as ``func(*args)``: what a crafted file may ask the unpickler to call."""

    def __init__(self, func, *args) -> None:
        self.func, self.args = func, args

    def __reduce__(self):
        return self.func, self.args


@pytest.mark.parametrize("method", ["cma", "ppo", "map-elites"])
def test_a_crafted_state_is_refused_on_resume_without_running(tiny_controller, tmp_path, method):
    from cli_runner import run
    from evo_design.search import METHODS
    import importlib
    fmt = importlib.import_module(f"evo_design.search.{method.replace('-', '_')}").STATE_FORMAT
    out, marker = tmp_path / "search", tmp_path / "ran"
    out.mkdir()
    state = out / METHODS[method].state_file
    state.write_bytes(pickle.dumps({"format": fmt, "history": [], "es": _RunsACommand(marker)}))
    proc = run("search", "--clip", "humanoid3d_walk", "--method", method, "--out", str(out),
               "--resume", "--checkpoint", str(tiny_controller), "--jobs", "1", "--test-clips", "0",
               check=False)
    assert proc.returncode == 2, proc.stderr
    assert not marker.exists()
    assert f"error: {state}: refused: the search state would load posix.system" in proc.stderr


def test_the_state_unpickler_admits_no_way_around_its_list(tmp_path):
    """Each of these would reach code through something the list admits: a getattr off an
    admitted class, a call of an admitted class, numpy's generator rebuilt with a foreign
    constructor, a ribs store that imports a module named in the file."""
    import cma
    from numpy.random import _pickle
    from ribs.archives._array_store import ArrayStore
    from evo_design.search.common import Evaluation, SearchStateError, read_state
    store = ArrayStore.__new__(ArrayStore)      # pickles as NEWOBJ, then BUILD {"_xp": name}
    store._xp = types.SimpleNamespace(__name__="no_such_array_module")
    crafted = {
        "getattr": (_Reduces(getattr, Evaluation, "__init__"),
                    "getattr(builtins.type, '__init__')"),
        "construct": (_Reduces(cma.CMAEvolutionStrategy, [0.0, 0.0], 0.5),
                      "a call of cma.evolution_strategy.CMAEvolutionStrategy"),
        "generator": (_Reduces(_pickle.__generator_ctor, "MT19937", Evaluation),
                      "numpy's generator rebuilt with the constructor"),
        "xp": (store, "the array module 'no_such_array_module' (in a ArrayStore)"),
    }
    for name, (obj, message) in crafted.items():
        path = tmp_path / f"{name}.pkl"
        path.write_bytes(pickle.dumps({"format": "x", "x": obj}, protocol=4))
        with pytest.raises(SearchStateError, match=f"{path}: refused: .*{re.escape(message)}"):
            read_state(path)


def test_real_states_of_every_method_read_back_equal(tiny_controller, walk, tmp_path):
    """The allow-list reads what each method saves (CMA-ES, PPO with torch tensors and a
    pending batch, MAP-Elites with both emitters) as plain pickle does."""
    from evo_design.search.common import read_state
    from evo_design.search.map_elites import MapElitesConfig, map_elites_search
    states = []
    for method, kill_after in (("cma", 6), ("ppo", 8)):     # in the second batch
        with pytest.raises(fault_hooks.Kill):               # a pending batch in the state
            _search(method, tiny_controller, walk, tmp_path / method, budget=WALK_STEPS * 12,
                    kill_after=kill_after)
        states.append(tmp_path / method / "state.pkl")
        with open(states[-1], "rb") as fh:
            assert pickle.load(fh)["pending"] is not None, method
    for emitter in ("es", "iso"):
        from evo_design.evaluator import Evaluator, EvaluatorConfig
        config = MapElitesConfig(budget=WALK_STEPS * 7, emitter=emitter, emitters=2, popsize=3,
                                 cells=(4, 3), seed=4, symmetric=True)
        with Evaluator(EvaluatorConfig(checkpoint=str(tiny_controller), jobs=1)) as ev:
            map_elites_search(walk, evaluator=ev, config=config,
                              state_path=tmp_path / f"{emitter}.pkl")
        states.append(tmp_path / f"{emitter}.pkl")
    for path in states:
        with open(path, "rb") as fh:
            plain = pickle.load(fh)
        assert pickle.dumps(_comparable(read_state(path))) == pickle.dumps(_comparable(plain)), path


def _comparable(obj):
    """``obj`` with torch tensors as numpy arrays (the two loaders rebuild storages apart)."""
    import torch
    if isinstance(obj, torch.Tensor):
        return ("tensor", str(obj.dtype), obj.numpy().tobytes(), tuple(obj.shape))
    if isinstance(obj, dict):
        return {k: _comparable(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_comparable(v) for v in obj]
    return obj


def test_a_state_saved_before_the_presets_searched_the_free_box(tmp_path):
    """A state whose settings hold no ``preset`` (saved before the presets) searched the free
    box: resumed under the default (human) preset it is refused, under ``free`` it goes on."""
    from dataclasses import asdict
    from evo_design.search.cma import STATE_FORMAT, CmaConfig
    from evo_design.search.common import (SearchStateError, checkpoint_digest, load_state,
                                          save_state)
    judge = tmp_path / "judge.pt"
    judge.write_bytes(b"a controller")
    old = asdict(CmaConfig(preset="free", symmetric=True))
    del old["preset"]
    path = tmp_path / "old.pkl"
    save_state(path, {"format": STATE_FORMAT, "config": old, "clips": [], "keep_clips": [],
                      "checkpoint": str(judge), "checkpoint_sha256": checkpoint_digest(judge)})
    # refused on the human preset's constraints, the first setting that differs
    with pytest.raises(SearchStateError, match=r"has constraints = \(\), this one \(\('height_m'"):
        load_state(path, fmt=STATE_FORMAT, kind="CMA-ES", config=CmaConfig(), clips=[],
                   checkpoint=str(judge))
    state = load_state(path, fmt=STATE_FORMAT, kind="CMA-ES", clips=[], checkpoint=str(judge),
                       config=CmaConfig(preset="free", symmetric=True))
    assert "preset" not in state["config"]
