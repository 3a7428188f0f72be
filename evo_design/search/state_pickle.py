"""Reading a search's state file without running what it carries (``StateUnpickler``).

A state (``search/common.py``) is a pickle of plain data, the project's ``Evaluation``s, numpy
arrays and random generators, the search method's own optimiser (``cma``'s strategy, ``ribs``'
archive and emitters) and, for the PPO design policy, torch tensors. Plain ``pickle`` would
call whatever a file names (``os.system`` ...). This unpickler admits an explicit allow-list:

* ``CALLABLES``: the only functions a state may *call* while it loads (numpy's array, dtype,
  scalar and generator rebuilders, with their arguments checked; ``OrderedDict``, ``range``,
  ``set``, ...; torch's tensor rebuild, with the storage read by the weights-only loader; a
  ``getattr`` that only fetches a public method of a numpy ``RandomState``, how ``cma`` keeps
  its sampler).
* ``CLASSES``: classes (and a few functions ``cma`` stores as option values) a state may
  *name*. An object of one is made empty (``cls.__new__``) and filled with its saved
  attributes, never constructed with arguments from the file: a file cannot call
  ``cma.CMAEvolutionStrategy(...)`` or any other constructor. ``ribs``' objects that restore
  their array module by name (``PickleXPMixin``) may only name numpy's.

Anything else (a class, function or module the file names, a call of a listed class) is
refused with ``SearchStateError`` naming the file and what it would load; nothing the file
carries has run by then. A new version of ``cma`` or ``ribs`` whose states name another class
is refused the same way (add the class here once read).
"""
from __future__ import annotations

import collections
import importlib
import io
import pickle
from pathlib import Path
from typing import Any, Callable

import numpy as np

__all__ = ["CALLABLES", "CLASSES", "Refused", "StateUnpickler"]

OLD_MODULES = {"evo_design.cma_search": "evo_design.search.cma",
               "evo_design.design_ppo": "evo_design.search.ppo"}
"""Where the search modules of older layouts live now."""
METHOD_MODULES = ("evo_design.search.cma", "evo_design.search.ppo")
SHARED_NAMES = frozenset({"Evaluation", "SearchResult", "SearchStateError"})
"""Classes a method's module once defined that ``search/common.py`` holds now."""
COMMON = "evo_design.search.common"

_BIT_GENERATORS = ("MT19937", "PCG64", "PCG64DXSM", "Philox", "SFC64")
_XP_MODULES = frozenset({"numpy", "array_api_compat.numpy"})
"""The array modules ``ribs``' objects may name (and so import) when they are restored."""

class Refused(pickle.UnpicklingError):
    """Raised inside the unpickler for what the allow-list does not admit."""


CLASSES = frozenset({
    f"{COMMON}.Evaluation", f"{COMMON}.SearchResult",
    "evo_design.search.ppo.DesignBatch",                  # the PPO search's pending batch
    # numpy: arrays, scalar types, generators and what they are built from
    "numpy.ndarray", "numpy.int8", "numpy.int16", "numpy.int32", "numpy.int64", "numpy.uint8",
    "numpy.uint32", "numpy.uint64", "numpy.float32", "numpy.float64", "numpy.bool_",
    "numpy.random.mtrand.RandomState", "numpy.random._generator.Generator",
    "numpy.random.bit_generator.SeedSequence",
    *(f"numpy.random._{n.lower().removesuffix('dxsm')}.{n}" for n in _BIT_GENERATORS),
    "numpy.linalg.eigh",                                   # a cma option's value
    # cma (the CMA-ES strategy, its options, samplers, boundary handling and archives)
    "cma.boundary_handler.BoundTransform", "cma.boundary_handler.BoundNone",
    "cma.evolution_strategy.CMAEvolutionStrategy",
    "cma.evolution_strategy._CMASolutionDict_functional", "cma.evolution_strategy._CMAStopDict",
    "cma.evolution_strategy._StopTolXStagnation", "cma.evolution_strategy._cc_from_c1",
    "cma.evolution_strategy._pass", "cma.logger.CMADataLogger",
    "cma.optimization_tools.BestSolution", "cma.options_parameters.CMAOptions",
    "cma.options_parameters.CMAParameters", "cma.options_parameters.is_feasible",
    "cma.recombination_weights.RecombinationWeights", "cma.sampler.GaussFullSampler",
    "cma.sigma_adaptation.CMAAdaptSigmaCSA",
    "cma.transformations.BoxConstraintsLinQuadTransformation",
    "cma.transformations.DiagonalDecoding", "cma.transformations.GenoPheno",
    "cma.transformations.RoundIntegerVariables", "cma.utilities.utils.BlancClass",
    "cma.utilities.utils.DictFromTagsInString", "cma.utilities.utils.ElapsedWCTime",
    "cma.utilities.utils.MoreToWrite", "cma.utilities.utils.SolutionDict",
    # ribs (MAP-Elites: the grid archive, its store, the emitters and the ranker)
    "ribs.archives._archive_stats.ArchiveStats", "ribs.archives._array_store.ArrayStore",
    "ribs.archives._grid_archive.GridArchive",
    "ribs.emitters._evolution_strategy_emitter.EvolutionStrategyEmitter",
    "ribs.emitters._iso_line_emitter.IsoLineEmitter",
    "ribs.emitters.opt._cma_es.CMAEvolutionStrategy", "ribs.emitters.opt._cma_es.DecompMatrix",
    "ribs.emitters.rankers.TwoStageImprovementRanker",
})
"""What a state may name: made empty and filled with saved attributes, never called."""


def _bit_generator(name: Any) -> Any:
    """One of numpy's bit generators, by name or class (what numpy's pickles give)."""
    from numpy.random import _pickle
    classes = {getattr(_pickle, n) for n in _BIT_GENERATORS}
    if not (name in _BIT_GENERATORS or name in classes):
        raise Refused(f"a numpy bit generator named {name!r}")
    return name if isinstance(name, type) else getattr(_pickle, name)


def _bit_generator_ctor(name: Any = "MT19937") -> Any:
    return _bit_generator(name)()


def _numpy_ctor(kind: str) -> Callable[..., Any]:
    """numpy's ``__generator_ctor`` / ``__randomstate_ctor`` with their arguments checked: a
    bit generator's name or instance, and numpy's own bit-generator constructor."""
    from numpy.random import _pickle
    from numpy.random.bit_generator import BitGenerator
    original = getattr(_pickle, f"__{kind}_ctor")
    trusted = {_pickle.__bit_generator_ctor, _bit_generator_ctor}

    def ctor(name: Any = "MT19937", bit_generator_ctor: Any = _bit_generator_ctor) -> Any:
        if bit_generator_ctor not in trusted:
            raise Refused(f"numpy's {kind} rebuilt with the constructor {bit_generator_ctor!r}")
        if isinstance(name, BitGenerator):
            return original(name)
        return original(_bit_generator_ctor(name))
    return ctor


def _seed_sequence(kind: Any, checksum: int, state: Any) -> Any:
    """numpy's Cython rebuilder of a ``SeedSequence`` (nothing but a ``SeedSequence``)."""
    from numpy.random import bit_generator
    if kind is not bit_generator.SeedSequence:
        raise Refused(f"a SeedSequence rebuilt as {kind!r}")
    return bit_generator.__pyx_unpickle_SeedSequence(kind, checksum, state)


def _reconstruct(kind: Any, *args: Any) -> Any:
    from numpy._core.multiarray import _reconstruct
    if not (isinstance(kind, type) and issubclass(kind, np.ndarray)):
        raise Refused(f"an array rebuilt as {kind!r}")
    return _reconstruct(kind, *args)


def _random_method(obj: Any, name: Any) -> Any:
    """``getattr(obj, name)`` for a public method of a numpy ``RandomState`` only (``cma``
    keeps ``np.random.randn`` as an option: pickled as ``getattr(generator, "randn")``)."""
    if not (isinstance(obj, np.random.RandomState) and isinstance(name, str)
            and not name.startswith("_") and callable(getattr(type(obj), name, None))):
        raise Refused(f"getattr({type(obj).__module__}.{type(obj).__qualname__}, {name!r})")
    return getattr(obj, name)


def _tensor_from_bytes(data: bytes) -> Any:
    """A torch storage pickled by ``torch.save`` inside a state, read with the weights-only
    loader (torch's own helper would read it with full pickle)."""
    import torch
    return torch.load(io.BytesIO(data), weights_only=True)


def _rebuild_tensor(*args: Any) -> Any:
    import torch._utils
    return torch._utils._rebuild_tensor_v2(*args)


def _callables() -> dict[str, Callable[..., Any]]:
    from numpy._core import multiarray
    calls: dict[str, Callable[..., Any]] = {
        "numpy.dtype": np.dtype, "numpy._core.multiarray.scalar": multiarray.scalar,
        "numpy._core.multiarray._reconstruct": _reconstruct,
        "numpy.random._pickle.__bit_generator_ctor": _bit_generator_ctor,
        "numpy.random._pickle.__generator_ctor": _numpy_ctor("generator"),
        "numpy.random._pickle.__randomstate_ctor": _numpy_ctor("randomstate"),
        "numpy.random.bit_generator.__pyx_unpickle_SeedSequence": _seed_sequence,
        "collections.OrderedDict": collections.OrderedDict,
        "builtins.range": range, "builtins.set": set, "builtins.frozenset": frozenset,
        "builtins.slice": slice, "builtins.complex": complex, "builtins.bytearray": bytearray,
        "builtins.getattr": _random_method,
        "torch._utils._rebuild_tensor_v2": _rebuild_tensor,
        "torch.storage._load_from_bytes": _tensor_from_bytes,
    }
    for name in ("scalar", "_reconstruct"):                 # numpy < 2 wrote numpy.core
        calls[f"numpy.core.multiarray.{name}"] = calls[f"numpy._core.multiarray.{name}"]
    return calls


CALLABLES = frozenset(_callables())
"""What a state may call while it loads (each checks its arguments where that matters)."""


class StateUnpickler(pickle._Unpickler):    # the Python unpickler: its opcodes can be checked
    """Unpickles a search state admitting only ``CALLABLES`` and ``CLASSES`` (finding classes
    pickled under an older module path where they are now); ``refuse`` builds the error for
    anything else (the caller's ``SearchStateError`` naming the file)."""

    dispatch = dict(pickle._Unpickler.dispatch)

    def __init__(self, file: Any, *, path: Path, refuse: Callable[[str], Exception]) -> None:
        super().__init__(file)
        self.path = path
        self.refuse = refuse
        self._calls = _callables()
        self._allowed_calls = set(map(id, self._calls.values()))

    def load(self) -> Any:
        try:
            return super().load()
        except Refused as err:          # a check inside one of the CALLABLES
            raise self.refuse(str(err)) from None

    def find_class(self, module: str, name: str) -> Any:
        module = OLD_MODULES.get(module, module)
        if module in METHOD_MODULES and name in SHARED_NAMES:
            module = COMMON
        key = f"{module}.{name}"
        if key in self._calls:
            return self._calls[key]
        if key not in CLASSES:
            raise self.refuse(key)
        obj: Any = importlib.import_module(module)
        for part in name.split("."):
            obj = getattr(obj, part)
        return obj

    def _check_call(self, func: Any) -> None:
        if id(func) not in self._allowed_calls:
            raise self.refuse(f"a call of {getattr(func, '__module__', '?')}."
                              f"{getattr(func, '__qualname__', type(func).__name__)}")

    def load_reduce(self) -> None:
        stack = self.stack
        args = stack.pop()
        self._check_call(stack[-1])
        stack[-1] = stack[-1](*args)
    dispatch[pickle.REDUCE[0]] = load_reduce

    def _new(self, cls: Any, args: tuple, kwargs: dict) -> Any:
        if not isinstance(cls, type):
            raise self.refuse(f"a new object of {cls!r}, which is not a class")
        return cls.__new__(cls, *args, **kwargs)

    def load_newobj(self) -> None:
        args = self.stack.pop()
        cls = self.stack.pop()
        self.append(self._new(cls, args, {}))
    dispatch[pickle.NEWOBJ[0]] = load_newobj

    def load_newobj_ex(self) -> None:
        kwargs = self.stack.pop()
        args = self.stack.pop()
        cls = self.stack.pop()
        self.append(self._new(cls, args, kwargs))
    dispatch[pickle.NEWOBJ_EX[0]] = load_newobj_ex

    def _refuse_instantiate(self) -> None:
        raise self.refuse("a protocol-0/1 instance (INST/OBJ), which calls its class")
    dispatch[pickle.INST[0]] = _refuse_instantiate
    dispatch[pickle.OBJ[0]] = _refuse_instantiate

    def load_build(self) -> None:
        state = self.stack[-1]
        inst = self.stack[-2]
        xp = state.get("_xp") if isinstance(state, dict) else None
        if type(inst).__module__.startswith("ribs.") and xp is not None and xp not in _XP_MODULES:
            raise self.refuse(f"the array module {xp!r} (in a {type(inst).__name__})")
        super().load_build()
    dispatch[pickle.BUILD[0]] = load_build
