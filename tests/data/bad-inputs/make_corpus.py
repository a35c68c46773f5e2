"""Writes the bad-input corpus next to this script (run once; the files are committed):

    python tests/data/bad-inputs/make_corpus.py

Each file (or directory) under maps/, predictions/, scenes/, geoqa/, checkpoints/ and plugins/ is one
bad (or borderline) input; ``expected.json`` says what geovla must answer for it: ``{"error": regex}``
(a one-line error matching it, no traceback) or ``{"ok": regex}`` (success whose output matches it).
tests/robust/test_bad_input_corpus.py drives every entry through the command a user would run.
"""

from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[2]
FIXTURES = REPO / "tests" / "data" / "navsim-fixtures" / "scenes.jsonl.gz"
EXPECTED: dict[str, dict[str, str]] = {}


def put(rel: str, content: str | bytes, **expect: str) -> None:
    path = HERE / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    EXPECTED[rel] = expect


# -- maps -------------------------------------------------------------------------------------------
ROAD = ('<road id="{rid}" junction="-1" length="{length}"><planView><geometry s="0" x="{x}" y="{y}" hdg="0" '
        'length="{length}">{geom}</geometry></planView><lanes><laneSection s="{s}"><center><lane id="0" '
        'type="none"/></center><right><lane id="-1" type="driving"><width sOffset="0" a="3.5" b="0" c="0" d="0"/>'
        '</lane></right></laneSection></lanes></road>')


def road(rid="1", length=30.0, x=0.0, y=0.0, geom="<line/>", s=0.0):
    return ROAD.format(rid=rid, length=length, x=x, y=y, geom=geom, s=s)


def xodr(*roads):
    return f"<OpenDRIVE><header/>{''.join(roads)}</OpenDRIVE>"


def cr(*lanelets):
    def pts(points):
        return "".join(f"<point><x>{x!r}</x><y>{y!r}</y></point>" for x, y in points)
    body = "".join(f'<lanelet id="{i}"><leftBound>{pts(le)}</leftBound><rightBound>{pts(ri)}</rightBound>'
                   f"<laneletType>urban</laneletType></lanelet>" for i, (le, ri) in enumerate(lanelets, 1))
    return (f'<?xml version="1.0" ?>\n<commonRoad benchmarkID="T-1_1_T-1" commonRoadVersion="2020a" '
            f'timeStepSize="0.1">{body}</commonRoad>\n')


good_lanelet = ([(0.0, 3.5), (50.0, 3.5)], [(0.0, 0.0), (50.0, 0.0)])
put("maps/empty.xodr", "", error=r"the map file is empty")
put("maps/utf16.xodr", xodr(road()).encode("utf-16"), error=r"is UTF-16 text; geovla reads map files in UTF-8")
put("maps/binary.xml", bytes(range(256)) * 4, error=r"unsupported map format \(a binary file\)")
put("maps/plain.txt", "lanes: 3\n", error=r"unsupported map format \(not XML\)")
put("maps/kml.xml", "<kml/>", error=r"unsupported map format \(XML, but no reader knows its root element\)")
put("maps/truncated.xodr", xodr(road())[:200], error=r"malformed XML")
put("maps/no-roads.xodr", xodr(), error=r"no <road> elements")
put("maps/section-beyond-road.xodr", xodr(road(s=100.0)), error=r"the map has no lanes")
put("maps/huge-roads.xodr", xodr(*(road(str(i), 99999.0, y=10.0 * i) for i in range(50))),
    error=r"asks for 5000 km of lanes \(50 roads\).*GEOVLA_MAP_MAX_LANE_KM")
put("maps/long-arc.xodr", xodr(road(length=99999.0, geom='<arc curvature="0.0001"/>')), error=r"asks for 100 km of lanes")
put("maps/coords-1e300.xodr", xodr(road(x=1e300)), error=r"coordinate of 1e\+300 m, beyond the \+-1e\+08 m")
put("maps/nan-curvature.xodr", xodr(road(geom='<arc curvature="nan"/>')), error=r"not finite")
put("maps/no-lanelets.xml", cr(), error=r"no <lanelet> elements|no lanes")
put("maps/lanelet-1e300.xml", cr(([(0.0, 3.5), (1e300, 3.5)], [(0.0, 0.0), (1e300, 0.0)])), error=r"1e\+300")
put("maps/swapped-bounds.xml", cr(good_lanelet, ([(0.0, 10.5), (50.0, 10.5)], [(0.0, 14.0), (50.0, 14.0)])),
    ok=r"lanes:\s+2 ")
put("maps/no-lanelets.osm", "<?xml version='1.0'?><osm version='0.6'><node id='1' lat='49.0' lon='8.4'/></osm>",
    error=r"no lanes|no lanelet")

# -- predictions (scored against the first two NAVSIM fixture scenes) -------------------------------
with gzip.open(FIXTURES, "rt", encoding="utf-8") as f:
    recs = [json.loads(next(f)) for _ in range(2)]
ids = [r["scene"]["id"] for r in recs]
traj = [r["scene"]["agent_trajectory"] for r in recs]


def preds(entries: dict) -> str:
    return json.dumps(entries)


put("predictions/invalid-json.json", '{"a": ', error=r"invalid JSON at line 1")
put("predictions/utf16.json", preds({ids[0]: {"poses": traj[0]}}).encode("utf-16"), error=r"not UTF-8 text")
put("predictions/list.json", "[1, 2]", error=r"expected an object mapping scene tokens")
put("predictions/duplicate.json", '{"%s": {"poses": %s},\n "%s": {"poses": %s}}' % (ids[0], traj[0], ids[0], traj[0]),
    error=r"duplicate.json:2: duplicate prediction for scene token")
put("predictions/duplicate.jsonl", "".join(json.dumps({"token": ids[0], "poses": traj[0]}) + "\n" for _ in range(2)),
    error=r"duplicate.jsonl:2: duplicate prediction for scene token")
put("predictions/no-token.jsonl", json.dumps({"poses": traj[0]}) + "\n", error=r"no-token.jsonl:1: expected a 'token' string")
put("predictions/unknown-token.json", preds({"nope": {"poses": traj[0]}}), error=r"unknown scene tokens")
put("predictions/bad-format.json", json.dumps({"format": "other/9", "predictions": {}}), error=r"unsupported predictions format")
put("predictions/partial.json", preds({ids[0]: {"poses": traj[0]}}), exit3=r"1 of 2 scenes are missing or invalid")
put("predictions/string-coordinate.json",
    preds({ids[0]: {"poses": [["1.0", 0, 0]] + traj[0][1:]}, ids[1]: {"poses": traj[1]}}),
    exit3=r"poses\[0\]\[0\] is str '1.0', expected a number")
put("predictions/bool-coordinate.json",
    preds({ids[0]: {"poses": [[True, 0, 0]] + traj[0][1:]}, ids[1]: {"poses": traj[1]}}),
    exit3=r"poses\[0\]\[0\] is bool True, expected a number")
put("predictions/nan-pose.json", '{"%s": {"poses": [[NaN, 0, 0]]}, "%s": {"poses": %s}}' % (ids[0], ids[1], traj[1]),
    exit3=r"1 of 2 scenes are missing or invalid")
put("predictions/short-horizon.json", preds({ids[0]: {"poses": traj[0][:4]}, ids[1]: {"poses": traj[1]}}),
    exit3=r"shorter than the 4 s NAVSIM scores")
put("predictions/bad-interval.json", preds({ids[0]: {"poses": traj[0], "interval_length": "fast"}}),
    error=r"interval_length: expected a finite number")
put("predictions/complete.json", preds({i: {"poses": t} for i, t in zip(ids, traj)}), ok=r"valid: 2  invalid: 0")

# -- scenes: scoring scene files ---------------------------------------------------------------------
put("scenes/invalid-json.jsonl", '{"scene": \n', error=r"invalid JSON")
put("scenes/utf16.jsonl", json.dumps(recs[0]).encode("utf-16")[:2000], error=r"not UTF-8 text")
put("scenes/not-an-object.jsonl", "[1, 2, 3]\n", error=r"scenes/not-an-object.jsonl:1")
put("scenes/wrong-format.jsonl", json.dumps({"scene": {"format": "other/1", "id": "x"}}) + "\n",
    error=r"wrong-format.jsonl:1")
put("scenes/truncated.jsonl.gz", gzip.compress(json.dumps(recs[0]).encode())[:300], error=r"truncated|compressed|gzip")
missing = json.loads(json.dumps(recs[0]))
del missing["scene"]["ego"]
put("scenes/missing-ego.jsonl", json.dumps(missing) + "\n", error=r"missing-ego.jsonl:1.*ego")
empty = HERE / "scenes" / "empty-dir"
empty.mkdir(parents=True, exist_ok=True)
(empty / ".keep").write_text("")
EXPECTED["scenes/empty-dir"] = {"error": r"not a scene dataset \(no manifest.json\)"}

# -- scenes: scene dataset directories (a real 2-scene build, then broken) ----------------------------


def dataset(rel: str, edit, **expect) -> None:
    from geovla_core.scenes.build import BuildConfig, build_dataset
    from geovla_core.scenes.camera import CameraConfig
    from geovla_core.maps import sample_map

    target = HERE / rel
    shutil.rmtree(target, ignore_errors=True)
    build_dataset(BuildConfig(maps=[sample_map("simple_4way_intersection.xodr")], n=2, seed=0, include_logged=False,
                              camera=CameraConfig(height=16, width=32, supersample=1)), target)
    edit(target)
    EXPECTED[rel] = expect


def _lines(d: Path, fn):
    lines = (d / "scenes.jsonl").read_text().splitlines()
    recs_ = [json.loads(x) for x in lines]
    fn(recs_)
    (d / "scenes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs_))


dataset("scenes/dataset-incomplete", lambda d: (d / ".geovla-incomplete").write_text("x"),
        error=r"incomplete scene dataset")
dataset("scenes/dataset-count-mismatch", lambda d: (d / "scenes.jsonl").write_text(
    (d / "scenes.jsonl").read_text().splitlines()[0] + "\n"), error=r"lists 2 scenes but scenes.jsonl has 1")
def _drop_first_image(d: Path) -> None:
    (d / json.loads((d / "scenes.jsonl").read_text().splitlines()[0])["image"]).unlink()


dataset("scenes/dataset-missing-image", _drop_first_image, error=r"missing image file",
        cmd="scenes show {path} --index 0 -o {tmp}/scene.png")
dataset("scenes/dataset-missing-image-scored", _drop_first_image, ok=r"valid: 2  invalid: 0")  # scoring reads no image
dataset("scenes/dataset-bad-field", lambda d: _lines(d, lambda rs: rs[0].update(command=[1, 2])),
        error=r"scenes.jsonl:1: field 'command'")
dataset("scenes/dataset-nan-expert", lambda d: _lines(d, lambda rs: rs[1]["expert"].update(
    poses=[[float("nan"), 0.0, 0.0]] * 8)), error=r"scenes.jsonl:2: field 'expert'")


def _version(d: Path) -> None:
    m = json.loads((d / "manifest.json").read_text())
    m["format_version"] = 99
    (d / "manifest.json").write_text(json.dumps(m))


dataset("scenes/dataset-future-version", _version, error=r"format_version' is 99, this geovla reads version 1")
dataset("scenes/dataset-ok", lambda d: None, ok=r"valid: 2  invalid: 0")

# -- Geo-QA -----------------------------------------------------------------------------------------


def qa(i=0, truth=None, **over):
    rec = {"id": f"mapqa_{i:06d}", "image": "map_qa_images/a.jpg", "category": "lane",
           "conversations": [{"from": "human", "value": "<image>\nHow many lanes?"},
                             {"from": "gpt", "value": "There are 3 lanes."}], "truth": truth or {"lane_count": 3}}
    rec.update(over)
    return json.dumps(rec) + "\n"


put("geoqa/invalid-json.jsonl", qa() + "{oops\n", error=r"invalid-json.jsonl:2: invalid JSON")
put("geoqa/utf16.jsonl", qa().encode("utf-16"), error=r"utf16.jsonl:1: not UTF-8 text")
put("geoqa/missing-field.jsonl", json.dumps({"id": "mapqa_000000"}) + "\n", error=r"missing field\(s\) image, category, conversations")
put("geoqa/bad-id.jsonl", qa(id="x1"), error=r"field 'id' must look like 'mapqa_001910'")
put("geoqa/unknown-category.jsonl", qa(category="weather"), error=r"unknown category 'weather'")
put("geoqa/escaping-image.jsonl", qa(image="../../etc/passwd"), error=r"escapes the dataset root")
put("geoqa/duplicate-id.jsonl", qa() + qa(), error=r"duplicate")
put("geoqa/truth-wrong-type.jsonl", qa(truth={"lane_count": "many"}),
    error=r"truth-wrong-type.jsonl:1: truth fact 'lane_count' must be a whole number >= 0, got 'many'")
put("geoqa/truth-nan.jsonl", qa(truth={"radius_m": float("nan")}), error=r"truth fact 'radius_m' is not finite")
put("geoqa/wrong-speaker.jsonl", qa(conversations=[{"from": "gpt", "value": "<image>\nq"}, {"from": "gpt", "value": "a"}]),
    error=r"conversations\[0\].from must be 'human'")
put("geoqa/no-image-token.jsonl", qa(conversations=[{"from": "human", "value": "How many?"}, {"from": "gpt", "value": "3"}]),
    error=r"must start with '<image>")
put("geoqa/good.jsonl", qa(), ok=r"1 record\(s\) had no answer and scored 0")

# -- checkpoints ------------------------------------------------------------------------------------
put("checkpoints/stage1/garbage.safetensors", b"\x10\x00\x00\x00garbage", error=r"not a readable geovla checkpoint")
put("checkpoints/stage1/empty.safetensors", b"", error=r"not a readable geovla checkpoint")
put("checkpoints/stage1/huge-header.safetensors", (2**40).to_bytes(8, "little") + b"{}",
    error=r"not a readable geovla checkpoint")
def _safetensors(rel: str, metadata: dict | None, **expect: str) -> None:
    import numpy as np
    from safetensors.numpy import save_file

    (HERE / rel).parent.mkdir(parents=True, exist_ok=True)
    save_file({"param/w": np.zeros((2, 2), np.float32)}, str(HERE / rel), metadata=metadata)
    EXPECTED[rel] = expect


_safetensors("checkpoints/stage1/no-geovla-header.safetensors", None, error=r"not a readable geovla checkpoint")
_safetensors("checkpoints/stage1/empty-geovla-header.safetensors", {"geovla": "{}"},
             error=r"not a readable geovla checkpoint .*missing")
_safetensors("checkpoints/stage1/bad-json-header.safetensors", {"geovla": "{oops"}, error=r"not a readable geovla checkpoint")
put("checkpoints/planner-no-marker/config.json", "{}", error=r"not a saved planner \(no geovla_planner.json\)")
put("checkpoints/planner-bad-marker/geovla_planner.json", "{oops", error=r"invalid JSON at line 1")
put("checkpoints/planner-no-name/geovla_planner.json", "{}", error=r"field 'planner' .* is missing")
put("checkpoints/planner-unknown/geovla_planner.json", json.dumps({"planner": "nope"}), error=r"unknown planner 'nope'")

# -- plugins (each a module file, loaded as an entry point would be) ----------------------------------
put("plugins/exits_at_import.py", "import sys\nsys.exit(3)\n", failure=r"import failed: SystemExit: 3")
put("plugins/raises_at_import.py", "raise RuntimeError('model weights missing')\n",
    failure=r"import failed: RuntimeError: model weights missing")
put("plugins/missing_dependency.py", "import geovla_no_such_dependency\n", failure=r"No module named 'geovla_no_such_dependency'")
put("plugins/exits_at_registration.py",
    "import sys\nfrom geovla_core import hookimpl\ngeovla_api = '>=1.0,<2'\n\n@hookimpl\n"
    "def geovla_register_planners(register):\n    sys.exit(0)\n", failure=r"register failed: .*SystemExit")
put("plugins/bad_name.py",
    "from geovla_core import hookimpl\ngeovla_api = '>=1.0,<2'\n\n@hookimpl\n"
    "def geovla_register_planners(register):\n    register('bad name!', lambda config=None: None)\n",
    failure=r"planner name 'bad name!' must be")
put("plugins/misspelled_hook.py",
    "from geovla_core import hookimpl\ngeovla_api = '>=1.0,<2'\n\n@hookimpl\n"
    "def geovla_register_planner(register):\n    pass\n", failure=r"did you mean 'geovla_register_planners'")
put("plugins/wrong_api.py", "geovla_api = '>=99'\n", failure=r"99")
put("plugins/duplicate_builtin.py",
    "from geovla_core import hookimpl\ngeovla_api = '>=1.0,<2'\n\n@hookimpl\n"
    "def geovla_register_scorers(register):\n    register('pdms', lambda **kw: None)\n",
    failure=r"scorer 'pdms' is already registered")

(HERE / "expected.json").write_text(json.dumps(dict(sorted(EXPECTED.items())), indent=1) + "\n")
print(f"wrote {len(EXPECTED)} corpus entries under {HERE}")
