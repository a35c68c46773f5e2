"""Every hook a geovla plugin can implement.

All hooks are callback style: geovla calls the hook with a ``register`` function and the plugin calls
``register(name, thing)`` once per thing it provides. New keyword arguments can be added to
``register`` later without breaking plugins. Every hook name starts with ``geovla_``.

A minimal plugin module::

    from geovla_core import hookimpl

    geovla_api = ">=1.0,<2"          # the core API versions this plugin supports

    @hookimpl
    def geovla_register_planners(register):
        register("my-planner", build_my_planner)   # build_my_planner(config: dict | None) -> planner

exposed through an entry point in its ``pyproject.toml``::

    [project.entry-points.geovla]
    my_planner = "my_package.plugin"

The built-in scorers, map readers (CommonRoad, OpenDRIVE) and Geo-QA generators are registered through these same hooks
(see ``geovla_core/_builtin_plugins.py``).
"""

from __future__ import annotations

from typing import Callable

import pluggy

PROJECT_NAME = "geovla"

hookspec = pluggy.HookspecMarker(PROJECT_NAME)
hookimpl = pluggy.HookimplMarker(PROJECT_NAME)

Register = Callable[..., None]


@hookspec
def geovla_register_backbones(register: Register) -> None:
    """Register vision-language backbone families.

    Arguments:
        register: ``register(name: str, factory, *, description: str = "")``. ``factory(config: dict |
            None = None)`` returns an object satisfying :class:`geovla_core.planner.Backbone` (an
            ``nn.Module``). ``config`` may name a local ``pretrained`` path to load with
            ``from_pretrained``, or a model config to build from.

    Returns: nothing; registrations go through ``register``.

    Example::

        @hookimpl
        def geovla_register_backbones(register):
            register("llava", LlavaBackbone.from_config, description="CLIP/SigLIP + Llama/Qwen2")
    """


@hookspec
def geovla_register_planners(register: Register) -> None:
    """Register planners (a backbone, a prompt builder and an action decoder put together).

    Arguments:
        register: ``register(name: str, factory, *, description: str = "")``. ``factory(config: dict |
            None = None)`` returns an object satisfying :class:`geovla_core.planner.Planner`.

    Returns: nothing.

    Example::

        @hookimpl
        def geovla_register_planners(register):
            register("dynvla", build_dynvla_planner, description="FAST-token autoregressive decoder")
    """


@hookspec
def geovla_register_scorers(register: Register) -> None:
    """Register trajectory scorers (closed-loop-style metrics such as NAVSIM's PDMS, open-loop L2).

    Arguments:
        register: ``register(name: str, factory, *, description: str = "")``. ``factory(**options)``
            returns a scorer object with ``score(scenes, predictions) -> result``.

    Returns: nothing.

    Example::

        @hookimpl
        def geovla_register_scorers(register):
            register("pdms", PDMScorer, description="NAVSIM v1.1 PDM score")
    """


@hookspec
def geovla_register_map_sources(register: Register) -> None:
    """Register readers of road-map file formats.

    Arguments:
        register: ``register(name: str, source, *, description: str = "")``. ``source`` has
            ``suffixes: tuple[str, ...]``, ``can_load(path) -> bool`` and ``load(path) -> RoadMap``,
            and may have ``load_tracks(path) -> list[LoggedTrack]`` for logged traffic and
            ``sample_maps() -> list[Path]`` for sample maps it ships (scene building uses them with the core's).

    Returns: nothing.

    Example::

        @hookimpl
        def geovla_register_map_sources(register):
            register("opendrive", OpenDriveSource(), description="ASAM OpenDRIVE .xodr")
    """


@hookspec
def geovla_register_scene_sources(register: Register) -> None:
    """Register readers of recorded driving datasets (logs + camera files + maps) into geovla scenes.

    Arguments:
        register: ``register(name: str, source, *, description: str = "")``. ``source`` has
            ``scenes(data, split, maps=None, **options) -> Iterator[RecordedScene]``: ``data`` is the
            dataset's root folder, ``split`` its split folder name, ``maps`` its map root (None: the
            source's default), ``options`` source-specific filters (``tokens``, ``logs``, ``limit``,
            ``holdout`` ... whatever the source documents). Each
            :class:`geovla_core.scenes.sources.RecordedScene` holds a :class:`~geovla_core.scenes.Scene`
            with its decoded front image and, optionally, the camera file's own bytes (kept as recorded).
            Errors are :class:`~geovla_core.errors.GeovlaError` naming the file and field.

    Returns: nothing. ``geovla scenes build --source NAME --data DIR --split SPLIT`` writes a scene
    dataset from a registered source (:func:`geovla_core.scenes.sources.build_from_source`).

    Example::

        @hookimpl
        def geovla_register_scene_sources(register):
            register("navsim", NavsimSceneSource(), description="OpenScene logs + sensor blobs + nuPlan maps")
    """


@hookspec
def geovla_register_qa_generators(register: Register) -> None:
    """Register Geo-QA generators (question-answer pairs about a scene).

    Arguments:
        register: ``register(name: str, generator, *, description: str = "")``. ``generator`` has
            ``category: str``, ``kind: str`` (``"static"`` or ``"dynamic"``) and
            ``generate(scene, rng) -> QAPair | None`` (None when the category has no meaningful answer).

    Returns: nothing.

    Example::

        @hookimpl
        def geovla_register_qa_generators(register):
            register("boundary", BoundaryQA(), description="distances to the road boundaries")
    """


@hookspec
def geovla_register_scoring_formats(register: Register) -> None:
    """Register readers of foreign scoring inputs: scene caches (such as NAVSIM metric caches) that
    ``geovla evaluate --metric-cache PATH`` scores, and prediction files (such as NAVSIM submission pickles)
    that ``geovla evaluate --predictions FILE`` reads when the file is not geovla's own JSON / JSONL.

    Arguments:
        register: ``register(name: str, reader, *, description: str = "")``. ``reader`` has
            ``kind: str`` (``"scenes"`` or ``"predictions"``), ``can_read(path) -> bool`` (cheap: looks at
            names and magic bytes) and ``load(path)``, returning a list of
            :class:`geovla_core.scoring.ScoringScene` (``"scenes"``) or ``{token: Trajectory}``
            (``"predictions"``); bad input raises a :class:`geovla_core.GeovlaError` naming the file. A
        ``load`` with a ``workers`` keyword gets ``geovla evaluate --workers``.

    Returns: nothing.

    Example::

        @hookimpl
        def geovla_register_scoring_formats(register):
            register("navsim-metric-cache", MetricCacheReader(), description="NAVSIM v1.1 metric caches")
    """
