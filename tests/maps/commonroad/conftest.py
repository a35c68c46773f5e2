"""Fixtures for the CommonRoad plugin tests: the bundled sample files and a small XML writer."""

from __future__ import annotations

import numpy as np
import pytest

from geovla_core.maps import sample_map


@pytest.fixture(scope="session")
def samples():
    """name -> path of the CommonRoad samples bundled with geovla-core (package data)."""
    names = ["USA_US101-4_1_T-1", "USA_Peach-4_8_T-1", "FRA_Anglet-1_1_T-1", "DEU_A9-3_1_T-1", "ZAM_Tutorial-1_1_T-1"]
    return {n: sample_map(n) for n in names}


def _pts(points) -> str:
    return "".join(f"<point><x>{float(x)!r}</x><y>{float(y)!r}</y></point>" for x, y in np.asarray(points, dtype=float))


def lanelet_xml(lid, left, right, *, left_mark=None, right_mark=None, extra="") -> str:
    lm = f"<lineMarking>{left_mark}</lineMarking>" if left_mark else ""
    rm = f"<lineMarking>{right_mark}</lineMarking>" if right_mark else ""
    return (f'<lanelet id="{lid}"><leftBound>{_pts(left)}{lm}</leftBound>'
            f"<rightBound>{_pts(right)}{rm}</rightBound>{extra}</lanelet>")


def scenario_xml(body: str, version: str = "2020a", dt: float = 0.1) -> str:
    return (f'<?xml version="1.0" ?>\n<commonRoad benchmarkID="TEST_Hand-1_1_T-1" commonRoadVersion="{version}" '
            f'timeStepSize="{dt}">\n{body}\n</commonRoad>\n')


@pytest.fixture
def write_xml(tmp_path):
    def write(body: str, name: str = "hand.xml", **kw):
        p = tmp_path / name
        p.write_text(scenario_xml(body, **kw))
        return p

    return write


@pytest.fixture(scope="session")
def cr():
    """The XML helpers (test modules cannot import conftest under --import-mode=importlib)."""
    import types

    return types.SimpleNamespace(lanelet=lanelet_xml, scenario=scenario_xml, pts=_pts)
