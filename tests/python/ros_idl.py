"""Standard ROS 2 message types as rosidl maps them to DDS, for the Cyclone DDS peers of the
tests (type names `pkg::msg::dds_::Type_`, fields in .msg order)."""

from dataclasses import dataclass

from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types as t


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: t.int32
    nanosec: t.uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: t.sequence[str]
    position: t.sequence[t.float64]
    velocity: t.sequence[t.float64]
    effort: t.sequence[t.float64]


@dataclass
class Clock(IdlStruct, typename="rosgraph_msgs::msg::dds_::Clock_"):
    clock: Time


@dataclass
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str
    value: str


@dataclass
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: t.uint8
    name: str
    message: str
    hardware_id: str
    values: t.sequence[KeyValue]


@dataclass
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header
    status: t.sequence[DiagnosticStatus]


# --- liayn_msgs, from msgs/msg/*.msg ------------------------------------------------------

@dataclass
class LipschitzDiagnostics(IdlStruct, typename="liayn_msgs::msg::dds_::LipschitzDiagnostics_"):
    header: Header
    env_steps: t.uint64
    iteration: t.uint64
    pairs: t.uint32
    c_validity_mean: t.float64
    c_validity_min: t.float64
    grad_d_norm_mean: t.float64
    grad_d_norm_max: t.float64
    d_expert_mean: t.float64
    d_agent_mean: t.float64
    reward_lipschitz_max: t.float64
    g_mean: t.float64
    g_max: t.float64
    actor_jacobian_mean: t.float64
    actor_jacobian_max: t.float64
    h_mean: t.float64
    h_max: t.float64
    kappa_mean: t.float64
    kappa_min: t.float64
    q_grad_norm_mean: t.float64
    q_grad_norm_max: t.float64
    gamma_sq_c: t.float64
    q_lipschitz_bound: t.float64
    premise_holds: bool
    weight_staleness: t.uint32


@dataclass
class Evaluation(IdlStruct, typename="liayn_msgs::msg::dds_::Evaluation_"):
    header: Header
    env: str
    env_steps: t.uint64
    iteration: t.uint64
    actor_version: t.uint64
    episodes: t.uint32
    return_mean: t.float64
    return_std: t.float64
    length_mean: t.float64
    length_std: t.float64
    returns: t.sequence[t.float64]
    lengths: t.sequence[t.uint32]
