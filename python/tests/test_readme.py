"""README's Python example runs as written (from the repository root), and says what it claims."""

import os
import re

from conftest import ROOT


def test_readme_python_example_runs(capsys):
    text = (ROOT / "README.md").read_text()
    section = text.split("## From Python", 1)[1].split("\n## ", 1)[0]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        scope = {}
        exec(compile(code, "README.md", "exec"), scope)
    finally:
        os.chdir(cwd)
    printed = float(capsys.readouterr().out.split()[-1])
    assert abs(printed - 10.0) < 0.5
    assert scope["fit"]["params"][0]["name"].endswith(".mass")
