import pytest

from bayesfoot.cli import main


def test_model_response_prints_table_and_writes_png(tmp_path, capsys):
    png = tmp_path / "resp.png"
    rc = main(["model", "response", "--model", "fas8", "--posture", "neutral", "--plot", str(png)])
    out = capsys.readouterr().out
    assert rc == 0
    assert "heel" in out and "toes" in out and "Table 17" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["resp.png"]  # no temporary file left


def test_model_response_clear_errors(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:  # a usage error: one line, exit 2
        main(["model", "response", "--posture", "sideways"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "invalid choice: 'sideways'" in err and len(err.strip().splitlines()) == 1
    assert main(["model", "response", "--model", "fas9"]) == 1
    assert "unknown model 'fas9'" in capsys.readouterr().err
    assert main(["model", "response", "--plot", str(tmp_path / "missing" / "x.png")]) == 1
    assert "does not exist" in capsys.readouterr().err


def test_model_list_names_parameters(capsys):
    assert main(["model", "list"]) == 0
    out = capsys.readouterr().out
    assert "k_heel_pad" in out and "fas7" in out and "N·m/rad" in out
