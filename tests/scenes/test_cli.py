from geovla_core.cli.main import main

from .conftest import map_path


def test_build_and_show(tmp_path, capsys):
    out = tmp_path / "ds"
    rc = main(["scenes", "build", "--maps", str(map_path("commonroad/ZAM_Tutorial-1_1_T-1.xml")), "--out", str(out),
               "--n", "2", "--seed", "1", "--size", "32x64"])
    assert rc == 0
    assert "wrote 2 scenes" in capsys.readouterr().out
    assert len(list((out / "front").glob("*.png"))) == 2
    png = tmp_path / "scene.png"
    assert main(["scenes", "show", str(out), "--index", "1", "-o", str(png)]) == 0
    assert png.stat().st_size > 10_000
    assert main(["scenes", "show", str(out), "--index", "5", "-o", str(png)]) == 1
    assert "out of range" in capsys.readouterr().err
    assert main(["scenes", "build", "--maps", str(tmp_path / "nope.xml"), "--out", str(out), "--n", "2"]) == 1
