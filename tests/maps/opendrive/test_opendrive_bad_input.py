"""Broken OpenDRIVE input: a MapError naming the file and the element, or a warning naming the id;
and hypothesis-mutated sample files, from which nothing but MapError may escape."""

from __future__ import annotations

import os
import random
import re
import tempfile
import warnings
from pathlib import Path

import pytest
from geovla_core.maps import sample_map
from geovla_core.maps.formats.opendrive import read_opendrive
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from geovla_core.errors import MapError
from geovla_core.maps import MapWarning, RoadMap

DATA = sample_map("e6mini.xodr").parent  # the OpenDRIVE samples bundled with geovla-core
ROAD = """<road id="{rid}" junction="-1" length="30">{link}
  <planView><geometry s="0" x="{x}" y="0" hdg="0" length="30">{geom}</geometry></planView>
  <lanes><laneSection s="0">{left}<center><lane id="0" type="none"/></center>
   <right><lane id="-1" type="driving"><link>{lanelink}</link>{width}<roadMark sOffset="0" type="solid"/></lane></right>
  </laneSection></lanes></road>"""


def road(rid: str = "1", link: str = "", x: float = 0.0, geom: str = "<line/>", left: str = "",
         lanelink: str = "", width: str = '<width sOffset="0" a="3.5" b="0" c="0" d="0"/>') -> str:
    return ROAD.format(rid=rid, link=link, x=x, geom=geom, left=left, lanelink=lanelink, width=width)


def write(tmp_path: Path, body: str, name: str = "bad.xodr") -> Path:
    p = tmp_path / name
    p.write_text(f"<OpenDRIVE><header/>{body}</OpenDRIVE>")
    return p


def test_truncated_file(tmp_path: Path) -> None:
    text = (DATA / "simple_4way_intersection.xodr").read_text()
    p = tmp_path / "trunc.xodr"
    p.write_text(text[: len(text) // 2])
    with pytest.raises(MapError, match=r"trunc\.xodr: malformed XML \(line \d+\)"):
        read_opendrive(p)


@pytest.mark.parametrize(
    "body, pattern",
    [
        (road(link='<link><successor elementType="road" elementId="99" contactPoint="start"/></link>'),
         r"road 1: successor road 99 does not exist"),
        (road(link='<link><successor elementType="junction" elementId="7"/></link>'), r"road 1: successor junction 7 does not exist"),
        (road() + '<junction id="5"><connection id="0" incomingRoad="1" connectingRoad="42" contactPoint="start"/></junction>',
         r"junction 5, connection 0 .*connectingRoad 42 does not exist"),
        (road(geom="<clothoid/>"), r"road 1, <clothoid> \(line \d+\): unknown geometry kind"),
        (road(geom='<arc curvature="abc"/>'), r"road 1, <arc> \(line \d+\): attribute curvature='abc' is not a number"),
        (road(geom='<arc curvature="nan"/>'), r"road 1, <arc> .*not finite"),
        (road(geom=""), r"road 1, <geometry> \(line \d+\): expected one geometry kind"),
        (road(width=""), r"road 1, laneSection 0, lane -1.*neither <width> nor <border>"),
        (road() + road(), r"road 1.*duplicate road id"),
        (re.sub(r"<planView>.*?</planView>", "<planView/>", road()),
         r"road 1: <planView> has no geometry"),
        (road().replace('id="-1" type="driving"', 'id="2" type="driving"'), r"lane id 2 on the wrong side"),
        ("", r"no <road> elements"),
        (road().replace('length="30">', 'length="1e308">'), r"road 1, <geometry> \(line \d+\): geometry length 1e\+308 outside"),
    ],
    ids=["missing-road", "missing-junction", "missing-connecting-road", "unknown-geometry", "nan-text", "nan", "empty-geometry",
         "no-width", "duplicate-road", "empty-planview", "wrong-side", "no-roads", "huge-length"],
)  # fmt: skip
def test_errors_name_file_and_element(tmp_path: Path, body: str, pattern: str) -> None:
    p = write(tmp_path, body)
    with pytest.raises(MapError, match=pattern) as info:
        read_opendrive(p)
    assert str(p) in str(info.value)


def test_wrong_root(tmp_path: Path) -> None:
    p = tmp_path / "x.xodr"
    p.write_text("<osm/>")
    with pytest.raises(MapError, match="root element is <osm>, expected <OpenDRIVE>"):
        read_opendrive(p)


def test_repairs_warn_with_the_id(tmp_path: Path) -> None:
    body = road(rid="1", link='<link><successor elementType="road" elementId="2" contactPoint="start"/></link>',
                lanelink='<successor id="-5"/>') + road(rid="2", x=30.0)  # fmt: skip
    with pytest.warns(MapWarning, match=r"road 1, laneSection 0, lane -1: link to lane -5 of road 2"):
        m = read_opendrive(write(tmp_path, body))
    assert m.lanes["1:0:-1"].successors == []
    neg = road(width='<width sOffset="0" a="3.5" b="0" c="0" d="0"/><width sOffset="10" a="-1" b="0" c="0" d="0"/>')
    with pytest.warns(MapWarning, match=r"road 1, laneSection 0, lane -1: negative width clamped"):
        read_opendrive(write(tmp_path, neg, "neg.xodr"))


def test_unknown_elements_are_ignored(tmp_path: Path) -> None:
    body = road().replace("<lanes>", "<surface><CRG file='x'/></surface><lanes>") + "<controller id='1'/>"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = read_opendrive(write(tmp_path, body))
    assert list(m.lanes) == ["1:0:-1"]


# -- fuzzing -----------------------------------------------------------------------------------
_NUM = re.compile(r'="(-?[0-9.eE+-]+)"')
_SAMPLES = [(DATA / n).read_text() for n in ("curve_road_mixed.xodr", "simple_4way_intersection.xodr")]


def _mutate(text: str, seed: int, kind: int) -> str:
    rng = random.Random(seed)
    if kind == 0:  # cut out a random slice (truncation, lost closing tags)
        a = rng.randrange(len(text))
        return text[:a] + text[a + rng.randrange(1, 400):]
    if kind == 1:  # replace numeric attribute values with hostile ones
        hostile = ["nan", "inf", "-1", "0", "1e308", "-3.5", "", "x", "1e-300", "7"]
        spots = list(_NUM.finditer(text))
        out = text
        for m in sorted(rng.sample(spots, k=min(len(spots), rng.randint(1, 6))), key=lambda m: -m.start()):
            out = out[: m.start(1)] + rng.choice(hostile) + out[m.end(1):]
        return out
    if kind == 2:  # drop a random element (references to it dangle)
        tags = [m for m in re.finditer(r"<(road|lane|geometry|laneLink|connection|link|width|laneSection)\b[^>]*?(/>|>)", text)]
        m = rng.choice(tags)
        if m.group(2) == "/>":
            return text[: m.start()] + text[m.end():]
        close = text.find(f"</{m.group(1)}>", m.end())
        return text[: m.start()] + text[close + len(m.group(1)) + 3:] if close > 0 else text[: m.start()]
    # swap ids and references around
    ids = re.findall(r'(?:id|elementId|incomingRoad|connectingRoad|from|to)="([^"]*)"', text)
    a, b = rng.choice(ids), rng.choice(ids)
    return text.replace(f'"{a}"', '"__tmp__"').replace(f'"{b}"', f'"{a}"').replace('"__tmp__"', f'"{b}"')


# derandomize: the same examples on every run, so CI never fails on a newly drawn input (a flake);
# database=None: no .hypothesis/ folder written into the checkout
@settings(max_examples=30, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(sample=st.sampled_from(range(len(_SAMPLES))), seed=st.integers(0, 2**32 - 1), kind=st.integers(0, 3))
def test_fuzzed_samples_raise_only_map_error(sample: int, seed: int, kind: int) -> None:
    text = _mutate(_SAMPLES[sample], seed, kind)
    fd, name = tempfile.mkstemp(suffix=".xodr")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MapWarning)
            try:
                result = read_opendrive(Path(name), resolution=1.0)
            except MapError as exc:
                assert name in str(exc)
            else:
                assert isinstance(result, RoadMap)
    finally:
        os.unlink(name)
