"""The facts Geo-QA answers state, with their stated tolerances (the probe's answer key).

Every key a generator puts into ``QAPair.truth`` must be here (or be added with :func:`register_fact`
by the plugin that adds the generator). Tolerances are wider than the rounding of the generated
answers, so a generator's own answers always score 100, and tight enough that a wrong scene's answer
is usually wrong.
"""

from __future__ import annotations

from .parsing import FactSpec

__all__ = ["FACTS", "register_fact", "fact"]

_NEG = r"\bnot\b|cannot|\bno\b|n't\b|\bnone\b|\bneither\b|\bnor\b|prohibit|forbid|illegal|impossible|unavailable"
_ALLOWED = (("not_allowed", _NEG), ("allowed", r"allow|possible|permit|\bcan\b|\bmay\b|available|legal"))
_YES_NO = (("no", _NEG), ("yes", r"."))
_LINE = (
    ("dashed", r"dash|broken"),
    ("solid", r"solid|continuous"),
    ("curb", r"\bcurb|\bkerb"),
    ("road_border", r"road (?:border|edge)|edge of the (?:road|carriageway)|pavement edge"),
    ("unmarked", r"unmarked|no (?:lane )?marking|virtual|without (?:a )?marking"),
)
_AGENT_TYPES = (
    ("pedestrian", r"pedestrian|person|walker"),
    ("bicycle", r"bicycle|cyclist|bike\b"),
    ("motorcycle", r"motorcycl|motorbike"),
    ("truck", r"truck|lorry"),
    ("bus", r"\bbus\b"),
    ("car", r"\bcar\b|(?<!ego )vehicle"),
)

FACTS: dict[str, FactSpec] = {}


def register_fact(spec: FactSpec) -> FactSpec:
    """Make a fact known to the probe (plugins adding a generator with new facts call this)."""
    if spec.name in FACTS and FACTS[spec.name] != spec:
        raise ValueError(f"fact {spec.name!r} is already defined differently")
    FACTS[spec.name] = spec
    return spec


def fact(name: str) -> FactSpec:
    try:
        return FACTS[name]
    except KeyError:
        raise KeyError(f"unknown Geo-QA fact {name!r}; known: {', '.join(sorted(FACTS))}") from None


for _spec in (
    # -- lane --------------------------------------------------------------------------------------
    FactSpec("lane_count", "count", cue=r"lanes?\b", nouns=r"lanes?|carriageway lanes?"),
    FactSpec("ego_lane_from_left", "ordinal", cue=r"from the left|leftmost|only lane|single lane", side="left"),
    FactSpec("ego_lane_from_right", "ordinal", cue=r"from the right|rightmost|only lane|single lane", side="right"),
    FactSpec("left_line", "choice", cue=r"\bleft\b", choices=_LINE),
    FactSpec("right_line", "choice", cue=r"\bright\b", choices=_LINE),
    FactSpec("lane_change_left", "choice", cue=r"\bleft\b", choices=_ALLOWED),
    FactSpec("lane_change_right", "choice", cue=r"\bright\b", choices=_ALLOWED),
    # -- geometry ----------------------------------------------------------------------------------
    FactSpec("road_shape", "choice", choices=(
        ("left", r"(?:curv|turn|bend)\w*[^.;]*?\bleft\b|\bleft(?:-hand)?\s+(?:curve|bend|turn)"),
        ("right", r"(?:curv|turn|bend)\w*[^.;]*?\bright\b|\bright(?:-hand)?\s+(?:curve|bend|turn)"),
        ("straight", r"straight"),
    )),
    FactSpec("radius_m", "number", cue=r"radius", unit="m", rel_tol=0.25),
    FactSpec("heading_change_deg", "number", cue=r"heading|degrees|°|\bdeg\b", unit="deg", abs_tol=8.0, rel_tol=0.2),
    # -- intersection ------------------------------------------------------------------------------
    FactSpec("intersection_kind", "choice", cue=r"intersection|junction|crossroads|roundabout|way", choices=(
        ("three_way", r"three-way|3-way|\bt-(?:junction|intersection)|y-junction|three arms|3 arms"),
        ("four_way", r"four-way|4-way|crossroads|four arms|4 arms"),
        ("other", r"(?:five|six|multi|5|6)-way|complex|irregular|other|(?:five|six|5|6) arms"),
    )),
    FactSpec("intersection_distance_m", "number", cue=r"intersection|junction|crossroads|ahead|away", unit="m",
             abs_tol=3.0, rel_tol=0.15),
    FactSpec("intersection_arms", "count", cue=r"arms?|roads?|approach", nouns=r"arms?|approach(?:es)?|roads?|legs?"),
    FactSpec("inside_intersection", "choice", cue=r"inside|within|in the (?:intersection|junction)|already",
             choices=_YES_NO),
    FactSpec("crosswalk_ahead", "choice", cue=r"crosswalk|crossing|zebra", choices=_YES_NO),
    # -- boundary ----------------------------------------------------------------------------------
    FactSpec("left_boundary_m", "number", cue=r"\bleft\b", unit="m", abs_tol=0.5),
    FactSpec("right_boundary_m", "number", cue=r"\bright\b", unit="m", abs_tol=0.5),
    FactSpec("lane_width_m", "number", cue=r"wide|width", unit="m", abs_tol=0.3),
    FactSpec("right_edge", "choice", cue=r"\bright\b|edge|curb|kerb|shoulder", choices=(
        ("curb", r"\bcurb|\bkerb"), ("shoulder", r"shoulder"),
        ("road_border", r"road (?:border|edge)|unmarked edge|edge of the (?:road|carriageway)|drop-off|verge"),
    )),
    FactSpec("offroad_risk", "choice", cue=r"risk|off-road|leaving the road|departure", choices=(
        ("high", r"\bhigh\b"), ("moderate", r"moderate|medium"), ("low", r"\blow\b|small|minimal"),
    )),
    # -- topology ----------------------------------------------------------------------------------
    FactSpec("merge_ahead", "choice", cue=r"merg|join", choices=_YES_NO),
    FactSpec("split_ahead", "choice", cue=r"split|fork|diverg|branch", choices=_YES_NO),
    FactSpec("maneuver_left", "choice", cue=r"\bleft\b", choices=_ALLOWED),
    FactSpec("maneuver_straight", "choice", cue=r"straight", choices=_ALLOWED),
    FactSpec("maneuver_right", "choice", cue=r"\bright\b", choices=_ALLOWED),
    FactSpec("successor_count", "count", cue=r"continu|lead|connect|success|downstream|feed",
             nouns=r"(?:successor |following |downstream |onward )?lanes?|successors?|branch(?:es)?"),
    # -- dynamic -----------------------------------------------------------------------------------
    FactSpec("vehicle_count", "count", cue=r"vehicle|car", nouns=r"vehicles?|cars?"),
    FactSpec("pedestrian_count", "count", cue=r"pedestrian|people|person", nouns=r"pedestrians?|people|persons?"),
    FactSpec("cyclist_count", "count", cue=r"cyclist|bicycl|bike", nouns=r"cyclists?|bicycles?|bikes?"),
    FactSpec("lead_distance_m", "number", cue=r"ahead|lead|front|away|gap", unit="m", abs_tol=2.0, rel_tol=0.1),
    FactSpec("lead_speed_mps", "number", cue=r"speed|travel|moving|driving|stationary|\bat\b", unit="m/s", abs_tol=1.0, rel_tol=0.1),
    FactSpec("closing_count", "count", cue=r"clos|approach", nouns=r"agents?|vehicles?|road users?|objects?|participants?"),
    FactSpec("closing_distance_m", "number", cue=r"nearest|closest|away|distance", unit="m", abs_tol=2.0, rel_tol=0.1),
    FactSpec("closing_speed_mps", "number", cue=r"clos|approach|rate|speed", unit="m/s", abs_tol=1.0, rel_tol=0.15),
    FactSpec("nearest_type", "choice", cue=r"nearest|closest", choices=_AGENT_TYPES),
    FactSpec("nearest_distance_m", "number", cue=r"nearest|closest|away|distance", unit="m", abs_tol=1.5, rel_tol=0.1),
    FactSpec("nearest_position", "choice", cue=r"nearest|closest|ahead|behind|left|right|front", choices=(
        ("ahead", r"ahead|in front"), ("behind", r"behind|rear"), ("left", r"\bleft\b"), ("right", r"\bright\b"),
    )),
    FactSpec("ego_speed_mps", "number", cue=r"ego|travel|speed|driving|moving", unit="m/s", abs_tol=1.0, rel_tol=0.1),
    FactSpec("ego_motion", "choice", cue=r"accelerat|deceler|brak|slow|speed|constant|steady|stopp|stand", choices=(
        ("stopped", r"stopped|standing|stationary|at rest|standstill"),
        ("accelerating", r"accelerat|speeding up"),
        ("decelerating", r"decelerat|brak|slowing"),
        ("steady", r"constant|steady|cruis|maintain"),
    )),
    FactSpec("moving_count", "count", cue=r"moving|in motion", nouns=r"agents?|vehicles?|road users?"),
    FactSpec("stationary_count", "count", cue=r"stationary|parked|standing|stopped", nouns=r"agents?|vehicles?|road users?"),
):
    register_fact(_spec)
