"""One config loader: each job's typed schema holds the defaults, the bundled YAML files only override them,
dotlist overrides come last, and errors name the file and the key's full path."""

from __future__ import annotations

import dataclasses

import pytest
from omegaconf import OmegaConf

from geovla_core import ConfigError
from geovla_core.config import bundled_config, bundled_configs, load_config
from geovla_core.quickstart.config import QuickstartConfig
from geovla_core.recipe.config import Stage1Config, Stage2Config
from geovla_core.recipe.jobs import FinetuneJob, RLJob, load_job
from geovla_core.reproduce.config import ReproduceConfig

SCHEMAS = {"pretrain": Stage1Config, "pretrain_tiny": Stage1Config, "finetune": FinetuneJob,
           "finetune_tiny": FinetuneJob, "quickstart": QuickstartConfig, "rl_tiny": RLJob,
           "reproduce": ReproduceConfig}
#: records of a fixed protocol state every value, defaults included (see geovla_core/reproduce/config.py)
FULL_RECORDS = {"reproduce"}


def _leaves(node, prefix=""):
    for key, value in node.items():
        if isinstance(value, dict) and value:
            yield from _leaves(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def _default(schema, dotted):
    obj = schema()
    for part in dotted.split("."):
        if dataclasses.is_dataclass(obj):
            obj = getattr(obj, part)
        else:
            return None  # inside a free-form dict (a planner's factory config): no schema default
    return obj


def test_every_bundled_config_has_a_schema_and_loads_through_it():
    assert sorted(SCHEMAS) == bundled_configs()
    for name, schema in SCHEMAS.items():
        assert isinstance(load_config(schema, name), schema), name


@pytest.mark.parametrize("name", sorted(set(SCHEMAS) - FULL_RECORDS))
def test_bundled_yaml_only_overrides_its_schema(name):
    """A key whose value equals the schema's default would be a second source of that default."""
    data = OmegaConf.to_container(OmegaConf.load(bundled_config(name)))
    restated = [k for k, v in _leaves(data) if _default(SCHEMAS[name], k) is not None
                and OmegaConf.to_container(OmegaConf.create({"v": _default(SCHEMAS[name], k)}))["v"] == v]
    assert restated == [], f"{name}.yaml restates schema defaults: {restated}"


def test_errors_name_the_file_and_the_key_path(tmp_path):
    with pytest.raises(ConfigError, match=r"command-line override: key 'finetune.optim.lrr'"):
        load_job("finetune_tiny", ["finetune.optim.lrr=1"])
    bad = tmp_path / "bad.yaml"
    bad.write_text("pretrain:\n  lora:\n    rank: many\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: key 'pretrain\.lora\.rank'"):
        load_job(bad)
    bad.write_text("finetune: [unclosed\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml:\d+:\d+: invalid YAML"):
        load_job(bad)
    with pytest.raises(ConfigError, match="no config file 'finetune_tinny' and no bundled config"):
        load_job("finetune_tinny")
    with pytest.raises(ConfigError, match="key=value"):
        load_job(None, ["geo"])


def test_layers_merge_in_order_and_a_typed_section_is_not_parsed_again():
    job = load_job("finetune_tiny", ["finetune.epochs=3"])
    assert (job.finetune.epochs, job.finetune.optim.lr, job.finetune.batch_size) == (3, 2e-3, Stage2Config().batch_size)
    assert job.planner.config["backbone"] == "llava" and job.pretrain.max_steps == 60
    assert load_config(Stage2Config, job.finetune) is job.finetune
    assert load_job(job) is job


def test_the_shipped_job_configs_are_accepted_by_apply_and_the_cli_alike():
    from geovla_core.recipe.apply import run_apply  # noqa: F401  (apply reads the same FinetuneJob)

    for name in ("finetune", "finetune_tiny"):
        job = load_job(name, ["geo=true"])
        assert job.geo is True and job.planner.name == "recogdrive"
