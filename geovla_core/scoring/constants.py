"""NAVSIM v1.1 constants, in one place, with the arithmetic NAVSIM uses to derive them.

Every number here is taken from NAVSIM v1.1 (autonomousvision/navsim, tag v1.1) and nuplan-devkit v1.2;
see ``shared/reference/navsim-pdms-v1.1.md``. Derived values are computed with the same floating-point
operations as nuplan (e.g. ``half_length = (front + rear) / 2``) so ego boxes match bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# ---- ego vehicle: Chrysler Pacifica (nuplan get_pacifica_parameters) ---------------------------------
EGO_WIDTH = 1.1485 * 2.0  # [m] 2.297
EGO_FRONT_LENGTH = 4.049  # [m] rear axle to front bumper
EGO_REAR_LENGTH = 1.127  # [m] rear axle to rear bumper
EGO_WHEEL_BASE = 3.089  # [m]
EGO_LENGTH = EGO_FRONT_LENGTH + EGO_REAR_LENGTH
EGO_HALF_LENGTH = EGO_LENGTH / 2.0
EGO_HALF_WIDTH = EGO_WIDTH / 2.0
REAR_AXLE_TO_CENTER = EGO_HALF_LENGTH - EGO_REAR_LENGTH  # [m] 1.461

# ---- sampling ---------------------------------------------------------------------------------------
DT = 0.1  # [s] proposal interval
NUM_POSES = 40  # proposal poses after the initial state (4 s)
NUM_STATES = NUM_POSES + 1  # 41
NUM_OBSERVATION_FRAMES = 51  # 0 .. 5 s at 10 Hz (TTC looks up to 0.9 s past the horizon)
HORIZON_S = NUM_POSES * DT

# ---- LQR tracker (navsim BatchLQRTracker defaults) ---------------------------------------------------
Q_LONGITUDINAL = 10.0
R_LONGITUDINAL = 1.0
Q_LATERAL = (1.0, 10.0, 0.0)
R_LATERAL = 1.0
TRACKING_HORIZON = 10
JERK_PENALTY = 1e-4
CURVATURE_RATE_PENALTY = 1e-2
STOPPING_PROPORTIONAL_GAIN = 0.5
STOPPING_VELOCITY = 0.2  # [m/s]
INITIAL_CURVATURE_PENALTY = 1e-10

# ---- kinematic bicycle model -----------------------------------------------------------------------
MAX_STEERING_ANGLE = math.pi / 3
ACCEL_TIME_CONSTANT = 0.2  # [s]
STEERING_ANGLE_TIME_CONSTANT = 0.05  # [s]

# ---- scorer (PDMScorerConfig defaults / default_scoring_parameters.yaml) ------------------------------
PROGRESS_WEIGHT = 5.0
TTC_WEIGHT = 5.0
COMFORT_WEIGHT = 2.0
DRIVING_DIRECTION_WEIGHT = 0.0
DRIVING_DIRECTION_HORIZON_S = 1.0
DRIVING_DIRECTION_COMPLIANCE_THRESHOLD = 2.0  # [m]
DRIVING_DIRECTION_VIOLATION_THRESHOLD = 6.0  # [m]
TTC_STOPPED_SPEED_THRESHOLD = 5e-3  # [m/s] ego speed below which TTC is skipped
COLLISION_STOPPED_SPEED_THRESHOLD = 5e-2  # [m/s] ego / track "stopped" in the collision classifier
PROGRESS_DISTANCE_THRESHOLD = 5.0  # [m]
TTC_FUTURE_STEPS = (0, 3, 6, 9)  # np.arange(0, 10, 3): projections at 0, 0.3, 0.6, 0.9 s
AHEAD_ANGLE_DEG = 30.0  # nuplan is_agent_ahead tolerance (relative angle < 30 deg)
BEHIND_ANGLE_DEG = 150.0  # nuplan is_agent_behind tolerance (relative angle > 150 deg)
MAP_RADIUS = 100.0  # [m] half side of the square patch around the ego centre (PDM-Closed map query)

# ---- comfort bounds (pdm_comfort_metrics.py), strict inequalities -------------------------------------
MAX_ABS_MAG_JERK = 8.37  # [m/s^3]
MAX_ABS_LAT_ACCEL = 4.89  # [m/s^2]
MAX_LON_ACCEL = 2.40  # [m/s^2]
MIN_LON_ACCEL = -4.05  # [m/s^2]
MAX_ABS_YAW_ACCEL = 1.93  # [rad/s^2]
MAX_ABS_LON_JERK = 4.13  # [m/s^3]
MAX_ABS_YAW_RATE = 0.95  # [rad/s]

# ---- object types ------------------------------------------------------------------------------------
AGENT_TYPES = frozenset({"vehicle", "pedestrian", "bicycle"})
STATIC_TYPES = frozenset({"traffic_cone", "barrier", "generic_object", "czone_sign"})
OBJECT_TYPES = AGENT_TYPES | STATIC_TYPES

# ---- map layers ------------------------------------------------------------------------------------
LAYERS = ("LANE", "LANE_CONNECTOR", "ROADBLOCK", "ROADBLOCK_CONNECTOR", "INTERSECTION", "CARPARK_AREA")
LANE_LAYERS = frozenset({"LANE", "LANE_CONNECTOR"})
# NAVSIM's "drivable area" for DAC: roadblocks, intersections, car parks (DRIVABLE_AREA is never loaded).
DRIVABLE_LAYERS = frozenset({"ROADBLOCK", "INTERSECTION", "CARPARK_AREA"})


@dataclass(frozen=True)
class ReferencePlannerConfig:
    """PDM-Closed as NAVSIM v1.1's ``MetricCacheProcessor`` configures it."""

    speed_limit_fractions: tuple[float, ...] = (0.2, 0.4, 0.6, 0.8, 1.0)
    lateral_offsets: tuple[float, ...] = (-1.0, 1.0)  # [m] parallels of the centreline (which comes first)
    fallback_target_velocity: float = 15.0  # [m/s] when the current lane has no speed limit
    min_gap_to_lead_agent: float = 1.0  # [m]
    headway_time: float = 1.5  # [s]
    accel_max: float = 1.5  # [m/s^2]
    decel_max: float = 3.0  # [m/s^2]
    acceleration_exponent: float = 10.0
    leading_agent_update_rate: int = 2  # leading agent re-searched every 2nd step
    proposal_poses: int = 40  # proposals: 4 s at 0.1 s
    trajectory_poses: int = 50  # the chosen proposal is unrolled to 5 s
    map_radius: float = 100.0  # [m] objects farther from the ego centre are not forecast
    observation_sample_res: int = 2  # forecast occupancy map every 2nd step
    max_static_objects: int = 50
    max_dynamic_objects: tuple[int, int, int] = (50, 25, 10)  # nearest vehicles, pedestrians, bicycles
