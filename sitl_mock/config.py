"""Configuration of the simulated vehicles, their gimbal, camera and links."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

Autopilot = Literal["px4", "ardupilot"]


@dataclass
class CameraConfig:
    """The camera at component 100. Defaults: the paper's camera (5 x 3 mm sensor, 640 x 480 px, 8 mm).

    ``sensor_h_mm`` is along the image's horizontal axis (x, columns, ``resolution_h``), ``sensor_v_mm``
    along its vertical axis (y, rows, ``resolution_v``), as CAMERA_INFORMATION reports them.
    """

    sensor_h_mm: float = 5.0
    sensor_v_mm: float = 3.0
    resolution_h: int = 640
    resolution_v: int = 480
    focal_mm: float = 8.0
    focal_min_mm: float = 1.0
    focal_max_mm: float = 100.0
    zoom_rate_mm_s: float = 20.0  # finite zoom speed: the lens moves at most this fast
    focal_length_zoom: bool = True  # False: ZOOM_TYPE_FOCAL_LENGTH is refused, only RANGE/CONTINUOUS work
    vendor: str = "sitl_mock"
    model: str = "PTZ-5x3"


@dataclass
class GimbalConfig:
    """The gimbal device behind the manager at component 1 (joint angles in degrees, rates in deg/s).

    Joints are yaw (outer), roll, pitch (inner), angles of the camera relative to the vehicle's heading
    frame (roll and pitch stabilised against the horizon, yaw relative to the nose).
    """

    has_roll: bool = True
    roll_min_deg: float = -45.0
    roll_max_deg: float = 45.0
    pitch_min_deg: float = -120.0
    pitch_max_deg: float = 30.0
    yaw_min_deg: float = -180.0
    yaw_max_deg: float = 180.0
    max_rate_deg_s: float = 90.0
    initial_pitch_deg: float = -90.0  # looking straight down


@dataclass
class VehicleConfig:
    """One simulated vehicle (instance i has MAVLink system id i+1)."""

    instance: int = 0
    autopilot: Autopilot = "px4"
    firmware_version: str | None = None  # "1.15.0": the release it runs (None: the flavour's; sitl_mock/firmware.py)
    home_lat_deg: float = 47.397742  # the swarm origin (PX4 SITL's default home)
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0  # the swarm origin's ground, m AMSL
    #: the ground the vehicle stands on (its launch point and home), m above the origin's ground (< 0: below)
    ground_m: float = 0.0
    #: GPS altitude bias of this boot (m), in every AMSL value the vehicle reports; None: drawn in
    #: ±AMSL_BIAS_MAX_M from ``seed`` (sitl_mock/altitude.py)
    amsl_bias_m: float | None = 0.0
    spawn_e_m: float = 0.0  # ENU about the swarm origin
    spawn_n_m: float = 0.0
    spawn_yaw_deg: float = 0.0
    target_port: int = 14540  # sends to 127.0.0.1:target_port
    local_port: int = 24540  # ... from this port (0: any)
    gcs_port: int = 0  # 0: no ground-station link
    gcs_local_port: int = 0
    gcs_shared: bool = False  # the ground station shares the companion's instance (behind mavlink-router)
    host: str = "127.0.0.1"
    camera: CameraConfig = field(default_factory=CameraConfig)
    camera_proxy: bool = False  # the autopilot (comp 1) also answers for the camera as camera_device_id 1
    gimbal: GimbalConfig | None = None  # None: the flavour's default (3-axis PX4, pitch/yaw ArduPilot)
    params: dict[str, float] = field(default_factory=dict)  # overrides of the flavour's parameters
    wind_ne_m_s: tuple[float, float] = (0.0, 0.0)
    position_noise_m: float = 0.0  # 1-sigma noise on reported positions
    battery_capacity_s: float = 1200.0  # flight time on a full battery (sim seconds)
    loss_pct: float = 0.0
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    seed: int | None = None
    rc_present: bool = False  # a transmitter is on (False: flown without one, as a companion swarm usually is)
    rc_throttle: float = 0.5  # its throttle stick, 0 (down) .. 1 (up); 0.5 is centred

    @property
    def sysid(self) -> int:
        return self.instance + 1

    def gimbal_config(self) -> GimbalConfig:
        if self.gimbal is not None:
            return self.gimbal
        if self.autopilot == "ardupilot":
            return GimbalConfig(has_roll=False, roll_min_deg=0.0, roll_max_deg=0.0,
                                pitch_min_deg=-90.0, pitch_max_deg=25.0)
        return GimbalConfig()


@dataclass
class SimConfig:
    """Process-wide settings."""

    speed: float = 1.0  # clock scale: physics, rates and timeouts
    tick_hz: float = 50.0  # physics/telemetry tick, in sim time
    control_port: int = 0
    truth_path: str | None = None
    truth_rate_hz: float = 10.0
    signing_key: bytes | None = None

    def __post_init__(self) -> None:
        if not (self.speed > 0.0 and math.isfinite(self.speed)):
            raise ValueError("speed must be a positive number")
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ValueError("the signing key must be 32 bytes")
