"""Discovering the plugin must not import transformers: every geovla command pays for what it loads."""

import subprocess
import sys


def test_plugin_module_registers_without_importing_transformers():
    code = ("import sys, geovla_adapter_hf.plugin as p; names = []; "
            "p.geovla_register_backbones(register=lambda n, f, description='': names.append(n)); "
            "print(sorted(names)); print('transformers' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[0] == "['internvl', 'llava', 'qwen2-vl', 'qwen2.5-vl']"
    assert out[1] == "False"


def test_every_family_has_a_description():
    from geovla_adapter_hf import FAMILIES
    from geovla_adapter_hf.plugin import FAMILY_DESCRIPTIONS

    assert set(FAMILY_DESCRIPTIONS) == set(FAMILIES)
