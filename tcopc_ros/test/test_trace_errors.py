"""A trace file that is not a trace CSV: the error names the file, the line and the problem.

It never echoes the file: at most a short, visibly cut excerpt of a line that looks like
CSV numbers (digits, signs, dots, exponents, commas, blanks) is quoted (issue 12, item 5).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tcopc_ros.core.delay import TraceDelay, delay_profile_from_config
from tcopc_ros.core.inputs import input_from_config
from tcopc_ros.errors import ConfigError
from tcopc_ros.scenario import load_scenario

SECRET_LINES = ["root:x:0:0:root:/root:/bin/bash", "password=hunter2, token=abcdef123456",
                "daemon:x:1:1:daemon:/usr/sbin:/usr/sbin/nologin"]


def _readers(path: Path):
    """Every way a trace file is read: delay profile, TraceDelay, operator input."""
    return [
        lambda: TraceDelay.from_csv(path, 1.0, "nodes[0].delay.file"),
        lambda: delay_profile_from_config({"type": "trace", "file": str(path)}, "forward",
                                          "nodes[0].delay"),
        lambda: input_from_config({"type": "trace", "file": str(path)}),
    ]


def _error(read) -> str:
    with pytest.raises(ConfigError) as err:
        read()
    return str(err.value)


@pytest.fixture
def secret_file(tmp_path) -> Path:
    path = tmp_path / "secrets.txt"
    path.write_text("\n".join(SECRET_LINES) + "\n", encoding="utf-8")
    return path


@pytest.mark.parametrize("k", range(3))
def test_non_csv_file_is_named_not_echoed(secret_file, k):
    text = _error(_readers(secret_file)[k])
    assert str(secret_file) in text and "line 1" in text, text
    assert "\n" not in text
    text = text.replace(str(secret_file), "<path>")
    for line in SECRET_LINES:
        for piece in line.replace(",", ":").split(":"):
            if len(piece) >= 4:
                assert piece not in text, (piece, text)


@pytest.mark.skipif(not Path("/etc/passwd").is_file(), reason="no /etc/passwd here")
@pytest.mark.parametrize("k", range(3))
def test_password_file(k):
    """The issue's case: an input or delay trace pointing at the system's password file."""
    lines = Path("/etc/passwd").read_text(encoding="utf-8", errors="replace").splitlines()
    text = _error(_readers(Path("/etc/passwd"))[k])
    assert "/etc/passwd" in text and "line 1" in text, text
    first = lines[0]
    assert first not in text and first.split(":")[0] + ":" not in text, text
    assert "root" not in text


def test_input_trace_from_a_scenario(tmp_path, secret_file):
    import yaml

    raw = yaml.safe_load((Path(__file__).resolve().parents[1] / "tcopc_ros" / "scenarios"
                          / "paper-sine.yaml").read_text(encoding="utf-8"))
    raw["input"] = {"type": "trace", "file": secret_file.name}
    scenario = tmp_path / "s.yaml"
    scenario.write_text(yaml.safe_dump(raw), encoding="utf-8")
    msg = _error(lambda: load_scenario(scenario))
    assert msg.startswith("input.file: ") and "secrets.txt" in msg and "line 1" in msg, msg
    msg = msg.replace(str(tmp_path), "<tmp>")
    assert "hunter2" not in msg and "root" not in msg


@pytest.mark.parametrize("content, line, problem, excerpt", [
    ("time,delay\n0.0,0.1\n1.0\n", 3, "1 column", "'1.0'"),
    ("0.0,0.1\n0.5,0.2\n0.7,,\n", 3, "column 2 is not a number", "'0.7,,'"),
    ("0.0,0.1\n1.0,2.0\n" + "3.25;" * 30 + "\n", 3, "column 1 is not a number",
     "'" + ("3.25;" * 30)[:24] + "…' (cut)"),
    ("0.0,0.1\n1e5x,0.2\n", 2, "column 1 is not a number", None),
])
def test_csv_like_lines_are_quoted_short_and_cut(tmp_path, content, line, problem, excerpt):
    path = tmp_path / "d.csv"
    path.write_text(content, encoding="utf-8")
    for read in _readers(path):
        text = _error(read)
        assert f"line {line}" in text and "d.csv" in text, text
        if problem:
            assert problem in text, text
        if excerpt:
            assert excerpt in text, text
        else:
            assert "1e5x" not in text, text     # a letter: not a CSV-looking line


def test_quoted_excerpt_is_bounded(tmp_path):
    path = tmp_path / "long.csv"
    path.write_text("0,0\nx," + "1," * 5000 + "\n", encoding="utf-8")
    text = _error(_readers(path)[0])
    assert len(text) < 300 and "line 2" in text and "1,1,1" not in text   # 'x': not CSV
    path.write_text("0,0\n" + "1;" * 5000 + "\n", encoding="utf-8")
    for read in _readers(path):
        text = _error(read)
        assert len(text) < 300 and "…" in text, text


def test_empty_and_binary_files(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("# only a comment\n", encoding="utf-8")
    binary = tmp_path / "blob.bin"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR secret")
    for read in _readers(empty):
        assert "no data rows" in _error(read)
    for read in _readers(binary):
        text = _error(read)
        assert "blob.bin" in text and "secret" not in text and "IHDR" not in text, text


def test_good_traces_still_read(tmp_path):
    path = tmp_path / "ok.csv"
    path.write_text("# a trace\ntime,delay\n0.0, 0.1\n1.0,0.3\n2,2e-1\n", encoding="utf-8")
    prof = TraceDelay.from_csv(path, 0.5)
    assert prof.delay(1.0) == pytest.approx(0.15) and prof.delay(2.0) == pytest.approx(0.1)
    force = input_from_config({"type": "trace", "file": str(path)})
    assert force.force(1000, 1e-3) == pytest.approx(0.3)


def test_a_scenario_that_is_not_a_mapping_is_not_echoed(secret_file):
    """``--scenario /etc/passwd``: YAML reads the file as one text; the error describes it."""
    msg = _error(lambda: load_scenario(secret_file))
    assert msg == "scenario: expected a mapping of scenario fields, got <YAML text>", msg
    lst = secret_file.with_name("list.yaml")
    lst.write_text("- hunter2\n- x\n", encoding="utf-8")
    assert _error(lambda: load_scenario(lst)).endswith("got <YAML list>")


def test_too_large_trace_says_so(tmp_path, monkeypatch):
    from tcopc_ros.core import traces

    path = tmp_path / "big.csv"
    path.write_text("0,0\n" * 100, encoding="utf-8")
    monkeypatch.setattr(traces, "MAX_TRACE_BYTES", 50)
    text = _error(_readers(path)[2])
    assert "a CSV file of at most 50 bytes" in text and "(400 bytes)" in text, text
