"""The Geo-VLA training recipe: stage 1 (geometry-aware pretraining of the backbone) and stage 2.

Stage 1's entry point is :func:`geovla_core.recipe.stage1.pretrain`; its configuration is
:class:`geovla_core.recipe.config.Stage1Config`. Submodules are imported on use (they pull in torch
and peft), so importing this package is cheap.
"""
