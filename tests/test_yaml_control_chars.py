"""A YAML file with control characters YAML refuses (NUL, \\x01, ESC) is a one-line error with the
file, the line and the column -- not PyYAML's ReaderError traceback (issue 18, section 5)."""
import pytest

from robofish.cli import main as cli_main


@pytest.mark.parametrize("char,line,column", [("\x00", 1, 8), ("\x01", 3, 22), ("\x1b", 2, 1)])
def test_a_control_character_in_an_assembly_is_one_line_naming_the_file_line_and_column(char, line, column, tmp_path,
                                                                                         capsys):
    lines = ["name: x", "blocks:", "  a: {type: Constant}"]
    if line == 1:
        lines[0] += char
    elif line == 2:
        lines[1] = char + lines[1]
    else:
        lines[2] += char
    path = tmp_path / "bad.yaml"
    path.write_bytes(("\n".join(lines) + "\n").encode())
    out = tmp_path / "run.csv"
    out.write_text("kept\n", encoding="utf-8")
    for argv in (["graph", str(path)], ["simulate", str(path), "--out", str(out)]):
        assert cli_main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err == (f"robofish: error: {path}:{line}:{column}: malformed YAML: control character "
                       f"U+{ord(char):04X} is not allowed"), err
    assert out.read_text(encoding="utf-8") == "kept\n"


def test_a_control_character_in_a_schedule_file_is_one_line_too(tmp_path, capsys):
    path = tmp_path / "plan.yaml"
    path.write_bytes(b"- {t: 0, f: 1}\n- {t: 1, f: 2}\x00\n")
    assert cli_main(["simulate", "robofish", "--schedule", str(path), "--duration", "2",
                     "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("robofish: error: ") and "\n" not in err and f"{path}:2:15" in err, err
    assert "control character U+0000" in err
