"""The design search methods and their registry.

``METHODS`` maps a method's name (the CLI's ``--method``) to a :class:`SearchMethod`. Every
entry keeps one calling convention: ``method.config(...)`` builds its settings from the options
the methods share, and ``method.run(clips, evaluator=, config=, state_path=, resume=,
keep_clips=, on_start=, on_result=, on_generation=)`` runs (or resumes) one search and returns a
``SearchResult``. A method's module is imported only when it is used, so that choosing CMA-ES
never imports torch (nor MAP-Elites's ``ribs``). A method may take settings of its own beyond
the shared ones (``options``: its config's field names, which the CLI's options of the same
name set).
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, Callable

from evo_design.errors import SettingError
from evo_design.presets import DEFAULT_PRESET


@dataclass(frozen=True)
class SearchMethod:
    """One search method: where it lives and how the shared options map onto its settings."""

    name: str          # the CLI's --method value
    title: str         # how messages and plots name it
    state_file: str    # its resumable state inside a search's output folder
    module: str        # the module holding the search function and its config class
    function: str      # the search function in ``module``
    config_class: str  # the settings dataclass in ``module``
    options: tuple[str, ...] = ()  # its own settings (config fields) beyond the shared ones

    def _attr(self, name: str) -> Any:
        return getattr(importlib.import_module(self.module), name)

    @property
    def run(self) -> Callable[..., Any]:
        """The search function (see the module docstring for its calling convention)."""
        return self._attr(self.function)

    def config(self, *, budget: int, popsize: int | None, sigma0: float, symmetric: bool,
               seed: int, objective: str, keep_weight: float,
               fixed: tuple[tuple[str, float], ...] = (),
               constraints: tuple[tuple[str, float, float], ...] = (),
               preset: str = DEFAULT_PRESET, init: tuple[tuple[str, float], ...] = (),
               **own: Any) -> Any:
        """The method's settings from the shared options: ``popsize`` is CMA-ES's population
        and the PPO design policy's designs per update (``None``: the method's default);
        ``sigma0`` the initial step size (CMA-ES) or standard deviation (PPO), in normalised
        design units; ``fixed`` the (key, value) fields left out of the search;
        ``constraints`` the (property, low, high) bounds on the body (``evo_design.constraints``);
        ``preset`` the ranges a body may take (``evo_design.presets``); ``init`` the start
        design's (key, value) fields (default: the base body); ``own`` the method's own
        settings (names in ``options``; a name it does not take is a ``SettingError``)."""
        foreign = sorted(set(own) - set(self.options))
        if foreign:
            raise SettingError(f"search method {self.name} takes no setting {', '.join(foreign)}")
        return self._attr(self.config_class).from_options(
            budget=budget, popsize=popsize, sigma0=sigma0, symmetric=symmetric, seed=seed,
            objective=objective, keep_weight=keep_weight, fixed=fixed, constraints=constraints,
            preset=preset, init=init, **own)


METHODS: dict[str, SearchMethod] = {
    "cma": SearchMethod("cma", "CMA-ES", "cma_state.pkl", "evo_design.search.cma",
                        "cma_search", "CmaConfig"),
    "ppo": SearchMethod("ppo", "PPO design policy", "ppo_state.pkl", "evo_design.search.ppo",
                        "ppo_search", "PpoConfig"),
    "map-elites": SearchMethod("map-elites", "MAP-Elites", "map_elites_state.pkl",
                               "evo_design.search.map_elites", "map_elites_search",
                               "MapElitesConfig", options=("emitter", "emitters", "cells")),
}


def method(name: str) -> SearchMethod:
    """The registered method called ``name``; a ``ValueError`` naming the choices otherwise."""
    try:
        return METHODS[name]
    except KeyError:
        raise SettingError(f"search method must be one of {tuple(METHODS)}, got {name!r}") from None
