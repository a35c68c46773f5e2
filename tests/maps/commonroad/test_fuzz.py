"""Hypothesis-mutated CommonRoad files: the reader returns a map or raises MapError, nothing else."""

from __future__ import annotations

import re
import warnings

from geovla_core.maps.formats.commonroad import read_roadmap, read_tracks
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from geovla_core.maps import MapError, RoadMap

_NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e-?\d+)?")
_REPLACEMENTS = ["nan", "inf", "-1e400", "1e308", "", "abc", "0", "-0", "1e-320", "<", "&amp;", "]]>", "99999999"]


def _sample_text(samples, name: str, max_chars: int) -> str:
    """A prefix of a sample file closed after its last complete lanelet or obstacle, so mutations hit
    every element kind while the file stays small enough to parse hundreds of times per second."""
    text = samples[name].read_text()
    if len(text) <= max_chars:
        return text
    cut = max(text.rfind("</lanelet>", 0, max_chars), text.rfind("</dynamicObstacle>", 0, max_chars),
              text.rfind("</obstacle>", 0, max_chars))
    end = text.index(">", cut) + 1
    return text[:end] + "\n</commonRoad>\n"


@st.composite
def mutated(draw, base: str) -> str:
    text = base
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["truncate", "delete", "duplicate", "number", "attribute", "tag"]))
        n = len(text)
        if n < 10:
            break
        i = draw(st.integers(0, n - 1))
        if op == "truncate":
            text = text[:i]
        elif op == "delete":
            text = text[:i] + text[i + draw(st.integers(1, 400)):]
        elif op == "duplicate":
            j = min(n, i + draw(st.integers(1, 600)))
            text = text[:j] + text[i:j] + text[j:]
        elif op == "number":
            nums = list(_NUMBER.finditer(text))
            if nums:
                m = nums[draw(st.integers(0, len(nums) - 1))]
                text = text[: m.start()] + draw(st.sampled_from(_REPLACEMENTS)) + text[m.end():]
        elif op == "attribute":
            refs = [m for m in re.finditer(r'(ref|id)="(\d+)"', text)]
            if refs:
                m = refs[draw(st.integers(0, len(refs) - 1))]
                text = text[: m.start(2)] + draw(st.sampled_from(["1", "", "x", "3536", "43349"])) + text[m.end(2):]
        else:
            tags = list(re.finditer(r"<(/?)([A-Za-z]+)", text))
            if tags:
                m = tags[draw(st.integers(0, len(tags) - 1))]
                new = draw(st.sampled_from(["point", "lanelet", "x", "state", "bogus", "leftBound", "exact"]))
                text = text[: m.start(2)] + new + text[m.end(2):]
    return text


def _check(tmp_path, text: str) -> None:
    p = tmp_path / "fuzz.xml"
    p.write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for reader in (read_roadmap, read_tracks):
            try:
                out = reader(p)
            except MapError as exc:
                assert str(p) in str(exc) or "fuzz.xml" in str(exc)
                continue
            assert isinstance(out, (RoadMap, list))


# derandomize: the same examples on every run, so CI never fails on a newly drawn input (a flake);
# database=None: no .hypothesis/ folder written into the checkout
_SETTINGS = settings(max_examples=30, deadline=None, derandomize=True, database=None,
                     suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@_SETTINGS
@given(data=st.data())
def test_fuzz_2020a(samples, tmp_path, data):
    base = _sample_text(samples, "USA_Peach-4_8_T-1", 40_000)
    _check(tmp_path, data.draw(mutated(base)))


@_SETTINGS
@given(data=st.data())
def test_fuzz_2018b(samples, tmp_path, data):
    base = _sample_text(samples, "DEU_A9-3_1_T-1", 40_000)
    _check(tmp_path, data.draw(mutated(base)))
