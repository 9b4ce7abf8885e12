"""The README's DIPY tracking → .fiblet → render example runs as written."""

import re
import warnings

from conftest import REPO


def test_readme_example_runs(tmp_path, monkeypatch, capsys):
    text = (REPO / "README.md").read_text()
    m = re.search(r"<!-- readme-example -->\n```python\n(.*?)```", text, re.S)
    assert m, "README.md lost its example block"
    monkeypatch.chdir(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # keep the example current
        exec(compile(m.group(1), "README.md example", "exec"), {})
    out = capsys.readouterr().out
    assert "streamlines" in out and (tmp_path / "bundle.fiblet").is_file()
    assert "(480, 640, 4)" in out
