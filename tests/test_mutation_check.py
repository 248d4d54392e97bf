"""The mutation table of tools/mutation_check.py stays applicable to the code it names."""

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _module():
    spec = importlib.util.spec_from_file_location("mutation_check", ROOT / "tools" / "mutation_check.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod          # dataclasses need the module registered
    spec.loader.exec_module(mod)
    return mod


def test_every_mutation_pattern_occurs_exactly_once():
    mod = _module()
    assert mod.check_patterns() == []
    names = [mu.name for mu in mod.MUTATIONS]
    assert len(set(names)) == len(names)
    # the mutations issue 7 names are all in the table
    for required in ("phi_law_sign", "psi_law_sign", "psi_cotangent_transposed", "u_for_u_n_in_z", "u_r_sign",
                     "projection_off", "w_from_x_ref", "supervisor_never_switches"):
        assert required in names
    for mu in mod.MUTATIONS:
        assert mu.old != mu.new
