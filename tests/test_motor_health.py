"""Motor temperature and supply voltage from LowState (s3.motor_health), through the message
conversion (s3_ros.convert.lowstate_to_state): NaN where the robot does not report them (the
simulated G1's zeroed fields), the hottest sensor and the median voltage where it does."""

import math

import numpy as np
import pytest

from s3 import g1_spec
from s3.lowlevel import LowLevelState
from s3.motor_health import max_motor_temperature, supply_voltage


def test_zeroed_or_missing_fields_are_not_reported():
    assert math.isnan(max_motor_temperature(np.zeros((29, 2))))
    assert math.isnan(supply_voltage(np.zeros(29)))
    assert math.isnan(max_motor_temperature(np.full((29, 2), np.nan)))
    assert math.isnan(supply_voltage(np.full(29, np.nan)))


def test_hottest_sensor_and_median_voltage():
    t = np.full((29, 2), 31.0)
    t[12, 1] = 74.0
    assert max_motor_temperature(t) == 74.0
    v = np.full(29, 50.4)
    v[3], v[7] = 0.0, 12.0  # a dropout and a faulty reading move nothing
    assert supply_voltage(v) == pytest.approx(50.4)


def test_a_state_built_without_them_does_not_report_them():
    s = LowLevelState(q=np.zeros(29), dq=np.zeros(29), ddq=np.zeros(29), tau_est=np.zeros(29),
                      quaternion=np.array([1.0, 0, 0, 0]), gyroscope=np.zeros(3),
                      accelerometer=np.zeros(3), rpy=np.zeros(3), tick=0,
                      pelvis_position=np.zeros(3))
    assert s.motor_temperature.shape == (g1_spec.NUM_JOINTS, 2)
    assert math.isnan(max_motor_temperature(s.motor_temperature))
    assert math.isnan(supply_voltage(s.motor_voltage))


def test_lowstate_conversion_carries_temperature_and_voltage():
    convert = pytest.importorskip("s3_ros.convert", reason="needs the ROS environment")
    from unitree_hg.msg import LowState
    msg = LowState()
    assert math.isnan(max_motor_temperature(convert.lowstate_to_state(msg).motor_temperature))
    for i in range(g1_spec.NUM_JOINTS):
        msg.motor_state[i].temperature = [30 + i, 29]
        msg.motor_state[i].vol = 49.5
    msg.motor_state[30].temperature = [99, 99]  # an unused slot is not a body motor
    s = convert.lowstate_to_state(msg)
    assert max_motor_temperature(s.motor_temperature) == 30 + g1_spec.NUM_JOINTS - 1
    assert supply_voltage(s.motor_voltage) == pytest.approx(49.5)


def test_bridge_state_carries_them():
    msgs = pytest.importorskip("s3_msgs.msg", reason="needs the ROS environment")
    b = msgs.BridgeState(max_motor_temperature=float("nan"), supply_voltage=50.0)
    assert math.isnan(b.max_motor_temperature) and b.supply_voltage == 50.0
