"""Every ```python block of README.md runs as written and computes what it claims.

The blocks run in order in one namespace, in a fresh interpreter (a subprocess with a timeout,
``MPLBACKEND=Agg``, a temporary working directory). Each block states its result with one or
more lines

    # expect: <a Python boolean expression>

which are evaluated in the namespace after the block has run; each must be true. A python
block without an ``# expect:`` line fails the test (an example that claims nothing checks
nothing).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
TIMEOUT = 900  # s, the whole README

RUNNER = r'''
import json, re, sys, traceback
text = open(sys.argv[1], encoding="utf-8").read()
blocks = re.findall(r"^```python[ \t]*\n(.*?)^```", text, flags=re.S | re.M)
ns = {"__name__": "__main__"}
report = []
for i, code in enumerate(blocks):
    entry = {"block": i + 1, "expects": [], "error": None}
    report.append(entry)
    try:
        exec(compile(code, f"README python block {i + 1}", "exec"), ns)
    except BaseException:
        entry["error"] = traceback.format_exc(limit=6)
        break
    for expr in re.findall(r"^[ \t]*# expect:(.*)$", code, flags=re.M):
        try:
            entry["expects"].append([expr.strip(), bool(eval(expr.strip(), ns)), None])
        except Exception as err:
            entry["expects"].append([expr.strip(), False, repr(err)])
print("README-REPORT " + json.dumps(report))
'''


def run_readme(path: Path, cwd: Path) -> list[dict]:
    """Runs the python blocks of ``path``; returns one entry per block that ran."""
    env = {**os.environ, "MPLBACKEND": "Agg"}   # the installed package, as a reader has it
    proc = subprocess.run([sys.executable, "-c", RUNNER, str(path)], cwd=cwd, capture_output=True, text=True,
                          timeout=TIMEOUT, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (line,) = [ln for ln in proc.stdout.splitlines() if ln.startswith("README-REPORT ")]
    return json.loads(line[len("README-REPORT "):])


def problems(report: list[dict], num_blocks: int) -> list[str]:
    """What is wrong: a block that raised or did not run, has no expect line, or a false one."""
    out = []
    for entry in report:
        b = entry["block"]
        if entry["error"]:
            out.append(f"block {b} raised:\n{entry['error']}")
        elif not entry["expects"]:
            out.append(f"block {b} has no '# expect:' line")
        out += [f"block {b}: expect {expr!r} is false" + (f" ({err})" if err else "")
                for expr, ok, err in entry["expects"] if not ok]
    if len(report) < num_blocks and not any(e["error"] for e in report):
        out.append(f"only {len(report)} of {num_blocks} blocks ran")
    return out


def _count_blocks(text: str) -> int:
    import re

    return len(re.findall(r"^```python[ \t]*\n", text, flags=re.M))


def test_readme_python_blocks_run_and_their_expectations_hold(tmp_path):
    n = _count_blocks(README.read_text(encoding="utf-8"))
    assert n >= 1, "README has no python example"
    report = run_readme(README, tmp_path)
    assert not problems(report, n), "\n".join(problems(report, n))
    assert len(report) == n


def test_the_harness_catches_missing_false_and_failing_expectations(tmp_path):
    """Self-check on a small README: shared namespace, a block without expect, a false expect,
    an expect that raises, a block that raises (the later blocks do not run)."""
    fake = tmp_path / "README.md"
    fake.write_text("\n".join([
        "# t", "```python", "x = 2", "print('hello')", "# expect: x == 2", "```", "text",
        "```python", "y = 3 * x", "# expect: y == 6   # shared namespace", "# expect: y == 7", "# expect: z > 0", "```",
        "```python", "w = 1", "```",
        "```python", "raise ValueError('boom')", "# expect: True", "```",
        "```python", "# expect: True", "```", "```bash", "echo not python", "```", ""]), encoding="utf-8")
    report = run_readme(fake, tmp_path)
    assert [e["block"] for e in report] == [1, 2, 3, 4]
    got = problems(report, _count_blocks(fake.read_text()))
    assert got[0] == "block 2: expect 'y == 7' is false"
    assert got[1].startswith("block 2: expect 'z > 0' is false (NameError")
    assert got[2] == "block 3 has no '# expect:' line"
    assert got[3].startswith("block 4 raised:") and "ValueError: boom" in got[3]
    assert len(got) == 4
    assert problems(report[:1], 1) == []
