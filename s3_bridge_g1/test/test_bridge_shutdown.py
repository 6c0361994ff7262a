"""The bridge process's stop: a Ctrl-C or SIGTERM that lands inside rclpy's C++ message
conversion (pybind11 reports it as RuntimeError) ends the spin like any other stop, and a
RuntimeError without a stop request still propagates."""

import signal

import pytest

from s3_bridge_g1 import bridge_node


class _SignalInsideConversion:
    """An executor whose spin takes a message while SIGTERM arrives, as pybind11 reports it."""

    def spin(self) -> None:
        try:
            bridge_node._interrupt(signal.SIGTERM, None)
        except KeyboardInterrupt:
            raise RuntimeError("Unable to convert call argument '0' to Python object") from None


class _BrokenCallback:
    def spin(self) -> None:
        raise RuntimeError("a callback's own failure")


@pytest.fixture(autouse=True)
def _no_stop_request():
    bridge_node._STOP_REQUESTED.clear()
    yield
    bridge_node._STOP_REQUESTED.clear()


def test_a_signal_inside_message_conversion_is_a_clean_stop():
    bridge_node._spin(_SignalInsideConversion())     # returns: the finally block sends damping
    assert bridge_node._STOP_REQUESTED.is_set()


def test_a_runtime_error_without_a_stop_request_propagates():
    with pytest.raises(RuntimeError, match="own failure"):
        bridge_node._spin(_BrokenCallback())
