"""A node executable given a bad or missing params file says so in one line and exits 2."""

from __future__ import annotations

from pathlib import Path

import pytest

pytestmark = pytest.mark.ros


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (None, "does not exist"),
        ("decomposition: [\n", "is not valid YAML: expected the node content"),
        ("- a\n- b\n", "expected a mapping of node names"),
        # Valid YAML that rcl's own parser refuses.
        (
            "/**/decomposition:\n  ros__parameters:\n    a: {b: [1, {c: }]}\n",
            "Couldn't parse params file",
        ),
    ],
    ids=["missing", "not-yaml", "not-a-mapping", "refused-by-rcl"],
)
def test_a_bad_params_file_is_one_line_and_exit_2(
    tmp_path: Path, capsys, text: str | None, expected: str
) -> None:
    from vgd_ros.nodes.decomposition import main

    path = tmp_path / "params.yaml"
    if text is not None:
        path.write_text(text)
    assert main(["decomposition", "--ros-args", "--params-file", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert err.startswith("error: ")
    assert expected in err
    assert "Traceback" not in err
