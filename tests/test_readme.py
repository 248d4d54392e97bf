"""The README's Python example runs as written (shortened in simulated time)."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_example_composes_and_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "README has no python example"
    code = blocks[0]
    assert "simulator.AdvanceTo(10.0)" in code
    code = code.replace("simulator.AdvanceTo(10.0)", "simulator.AdvanceTo(1.5)")  # keep the suite fast
    namespace = {}
    exec(compile(code, str(README), "exec"), namespace)
    sigma = namespace["sigma"]
    assert sigma.shape[0] == 1 and sigma.shape[1] > 10000
    assert "max |sigma|" in capsys.readouterr().out
