"""report --quick: every scenario and preset sweep, index.html with the claims table; bad input."""
import json


from robofish.cli import main
from robofish.sims import report as R
from robofish.sims import scenarios as S


def test_quick_report_has_every_figure_and_the_claims_table(tmp_path, capsys):
    out = tmp_path / "report"
    assert main(["report", "--quick", "--quiet", "--out", str(out), "--assembly", "robofish"]) == 0
    page = (out / "index.html").read_text(encoding="utf-8")
    for fig in ("Fig. 6", "Fig. 7", "Fig. 8", "Fig. 9 (a)", "Fig. 9 (b)", "Fig. 10", "Fig. 11"):
        assert fig in page
    for name in S.list_scenarios():
        assert (out / f"{name}-robofish.png").is_file() and f"{name}-robofish.png" in page
    for fn in ("sweep-forward-Vx.png", "sweep-backward-Vx.png", "sweep-turning-turn_rate.png",
               "sweep-turning-turn_radius.png", "sweep-pitching-Vx.png", "sweep-pitching-Vz.png"):
        assert (out / fn).stat().st_size > 10_000 and fn in page
    rows = json.loads((out / "claims.json").read_text(encoding="utf-8"))
    assert len(rows) > 20 and page.count("reproduced</td>") >= len(rows)
    by = {r["claim"]: r["robofish"] for r in rows}
    # honest: the printed parameters swim far slower than Fig. 9(a) says (docs/model.md) ...
    assert by["steady forward speed Vx (simulated 0.122 m/s, measured 0.133 m/s)"][1] == "not reproduced"
    # ... while the tail-driven trends of Fig. 7 hold
    assert by["forward speed increases with the beat frequency"][1] == "reproduced"
    assert "0.133 m/s" in page                                  # the paper's measured value is shown
    assert not list(tmp_path.glob(".report.*"))                 # the staging directory is gone


def test_report_refuses_to_overwrite_a_foreign_directory_and_unknown_sets(tmp_path, capsys):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me", encoding="utf-8")
    assert main(["report", "--quick", "--out", str(foreign)]) == 2
    assert "is not an earlier output" in capsys.readouterr().err
    assert (foreign / "notes.txt").read_text(encoding="utf-8") == "keep me"
    assert main(["report", "--quick", "--out", str(tmp_path / "r"), "--assembly", "nosuchfish"]) == 2
    assert "nosuchfish" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_figure_order_follows_the_paper():
    figs = ["Fig. 11", "Fig. 9 (b)", "Fig. 6", "Fig. 9 (a)", "Fig. 7 (c, d)"]
    assert sorted(figs, key=R._figure_key) == ["Fig. 6", "Fig. 7 (c, d)", "Fig. 9 (a)", "Fig. 9 (b)", "Fig. 11"]


def test_the_calibrated_set_is_compared_when_shipped():
    from robofish.assembly import list_assemblies
    sets = [asm for _, asm in R.parameter_sets()]
    assert sets[0] == "robofish"
    assert ("robofish-calibrated" in sets) == ("robofish-calibrated" in list_assemblies())


def test_docs_quote_the_numbers_of_one_report():
    """Every number the docs mark (<!-- n:KEY -->value<!-- /n -->) and docs/paper.md's claims table
    are those of docs/paper-numbers.json, which `python -m robofish.sims.doc_numbers` writes from one
    full report run."""
    from robofish.sims import doc_numbers as D

    numbers = json.loads(D.NUMBERS.read_text(encoding="utf-8"))
    quoted = 0
    for path in D.doc_files():
        text = path.read_text(encoding="utf-8")
        for key, value in D.spans(text):
            assert key in numbers, f"{path.name}: <!-- n:{key} --> is not in {D.NUMBERS.name}"
            assert value == numbers[key], f"{path.name}: {key} says {value!r}, the report gave {numbers[key]!r}"
            quoted += 1
        if path.name == "paper.md":
            table = D.TABLE.search(text)
            assert table and table[2] == D.claims_table(numbers)
    assert quoted >= 10
    assert numbers["printed.reproduced"].endswith(f"of {len(numbers['rows'])}")


def test_the_quoted_claims_are_the_codes():
    """The stored table's claims are the ones the scenario files and the sweep presets declare now."""
    from robofish.sims import doc_numbers as D
    from robofish.sims import sweep as W

    numbers = json.loads(D.NUMBERS.read_text(encoding="utf-8"))
    declared = {(f"scenario {n}", c["text"]) for n in S.list_scenarios() for c in S.load_scenario(n).claims}
    declared |= {("sweep", c["text"]) for name in W.PRESETS for p in W.preset(name) for c in p.claims}
    stored = {(r["source"], r["claim"]) for r in numbers["rows"]}
    assert stored == declared
    assert numbers["labels"] == [label for label, _ in R.parameter_sets()]
