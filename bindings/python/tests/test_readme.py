"""bindings/python/README.md's quickstart is examples/quickstart.py, and it runs."""

import pathlib
import runpy

HERE = pathlib.Path(__file__).resolve().parent


def test_readme_snippet_is_the_quickstart_and_runs(capsys):
    snippet = (HERE.parent / "examples" / "quickstart.py").read_text()
    readme = (HERE.parent / "README.md").read_text()
    assert snippet in readme, "bindings/python/README.md's quickstart is not bindings/python/examples/quickstart.py"
    runpy.run_path(str(HERE.parent / "examples" / "quickstart.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert out.startswith("env: (64, 64, 3) uint8; agent top: (")
    assert "last push, ms per stage: {'preprocess':" in out
