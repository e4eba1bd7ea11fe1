"""Cost per call of the lean codec beside pymavlink's: ``python -m harness.bench.codec``.

A benchmark, not a test: it prints microseconds per call and asserts nothing.
"""
from __future__ import annotations

import timeit

from pymavlink.dialects.v20 import common as ref

from protocol import hil_codec as codec


def _us(fn, number: int = 20000) -> float:
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6


def main() -> None:
    controls = [0.51, 0.52, 0.49, 0.5] + [0.0] * 12
    imu = (0.01, -0.02, -9.81, 0.001, -0.002, 0.003, 0.21, 0.01, 0.42, 1013.25, 0.0, 12.5, 21.0)
    act_frame = codec.encode_hil_actuator_controls(1, 1, 1, 123456789, controls, 129, 1)
    sensor_frame = codec.encode_hil_sensor(1, 1, 1, 123456789, *imu, 0x1FFF)
    act_payload = act_frame[10:-2]
    sensor_payload = sensor_frame[10:-2]

    def read(frame: bytes):
        reader = codec.FrameReader()
        reader.feed(frame)
        return next(reader.frames())

    reader = codec.FrameReader()

    def read_steady(frame: bytes = sensor_frame):
        reader.feed(frame)
        return next(reader.frames())

    mav = ref.MAVLink(None, 1, 1)
    ref_act = ref.MAVLink_hil_actuator_controls_message(123456789, controls, 129, 1)
    ref_sensor = ref.MAVLink_hil_sensor_message(123456789, *imu, 0x1FFF, 0)
    rows = [
        ("encode_hil_actuator_controls", lambda: codec.encode_hil_actuator_controls(1, 1, 1, 123456789, controls, 129, 1)),
        ("decode_hil_actuator_controls", lambda: codec.decode_hil_actuator_controls(act_payload)),
        ("encode_hil_sensor", lambda: codec.encode_hil_sensor(1, 1, 1, 123456789, *imu, 0x1FFF)),
        ("decode_hil_sensor", lambda: codec.decode_hil_sensor(sensor_payload)),
        ("FrameReader feed+frame (HIL_SENSOR)", read_steady),
        ("new FrameReader+feed+frame", lambda: read(sensor_frame)),
        ("read + decode_hil_sensor", lambda: codec.decode_hil_sensor(read_steady().payload)),
        ("pymavlink pack HIL_ACTUATOR_CONTROLS", lambda: ref_act.pack(mav)),
        ("pymavlink pack HIL_SENSOR", lambda: ref_sensor.pack(mav)),
        ("pymavlink parse_buffer HIL_SENSOR", lambda: mav.parse_buffer(sensor_frame)),
    ]
    width = max(len(name) for name, _ in rows)
    for name, fn in rows:
        print(f"{name:<{width}}  {_us(fn):6.2f} us/call")


if __name__ == "__main__":
    main()
