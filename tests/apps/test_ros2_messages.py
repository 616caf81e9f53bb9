"""The ROS 2 types: names, fields and bytes against ROS 2 Humble's and Jazzy's definitions.

``rosbags`` ships the ROS 2 message definitions as a typestore and its own CDR codec, written
independently of Cyclone DDS: every type of ``safeteleop.apps.ros.ros2.messages`` must have the
ROS 2 name mangled as ROS 2 does on DDS, the same fields in the same order, and the same
bytes both ways for random values. The autopilots' own types (px4_msgs,
crazyflie_interfaces) are checked so against their definitions (``tests/stack_msgs.py``).
"""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safeteleop.apps.ros.ros2 import messages as ros2_messages
from safeteleop.apps.ros.ros2.messages import TYPES, dds_topic_name, dds_type_name
from tests.stack_msgs import DEFINITIONS as STACK_DEFINITIONS

typesys = pytest.importorskip("rosbags.typesys")
STORES = {
    "humble": typesys.get_typestore(typesys.Stores.ROS2_HUMBLE),
    "jazzy": typesys.get_typestore(typesys.Stores.ROS2_JAZZY),
}
NAME, BASE, ARRAY, SEQUENCE = 2, 1, 3, 4  # rosbags' Nodetype values
DRIVER_MSGS = Path(ros2_messages.__file__).parents[1] / "driver_msgs"
# The Touch drivers' types are not in ROS 2's core: rosbags parses their .msg files (the
# ROS 2 ports of omni_msgs and geomagic_control keep the ROS 1 fields).
for _store in STORES.values():
    for path in sorted(DRIVER_MSGS.glob("*/*.msg")):
        _store.register(
            typesys.get_types_from_msg(path.read_text(), f"{path.parent.name}/msg/{path.stem}")
        )
    # The autopilots' own types (PX4, crazyswarm2), from their definitions.
    for _name, _text in STACK_DEFINITIONS.items():
        _store.register(typesys.get_types_from_msg(_text, _name))


def random_message(store, msgtype, rng):
    """A rosbags message of ``msgtype`` with every leaf random."""
    values = {}
    for name, (kind, detail) in store.fielddefs[msgtype][1]:
        values[name] = random_value(store, int(kind), detail, rng)
    return store.types[msgtype](**values)


def random_value(store, kind, detail, rng):
    if kind == NAME:
        return random_message(store, detail, rng)
    if kind == ARRAY:
        (_, (base, _)), size = detail
        assert base in ("float64", "float32"), base
        return rng.normal(size=size).astype(base)
    if kind == SEQUENCE:
        (element_kind, element), _ = detail
        size = int(rng.integers(0, 4))
        if int(element_kind) == NAME:
            return [random_message(store, element, rng) for _ in range(size)]
        base = element[0]
        if base == "float64":
            return rng.normal(size=size)
        assert base == "bool", base
        return rng.integers(0, 2, size=size).astype(bool)
    base = detail[0]
    if base == "float64":
        return float(rng.normal() * 10.0 ** rng.integers(-3, 4))
    if base == "int32":
        return int(rng.integers(-(2**31), 2**31 - 1))
    if base == "uint32":
        return int(rng.integers(0, 2**32 - 1))
    if base == "uint8":
        return int(rng.integers(0, 255))
    if base == "int8":
        return int(rng.integers(-128, 127))
    if base == "uint64":
        return int(rng.integers(0, 2**63 - 1))
    if base == "float32":
        return float(np.float32(rng.normal() * 10.0 ** rng.integers(-3, 4)))
    if base == "bool":
        return bool(rng.integers(0, 2))
    if base == "byte":  # an octet; rosbags packs it signed, so both agree on 0..127
        return int(rng.integers(0, 127))
    if base == "string":
        return "".join(chr(c) for c in rng.integers(97, 123, size=int(rng.integers(0, 12))))
    raise AssertionError(f"a field type the test does not know: {base}")


def flatten(message):
    """The leaves of a rosbags message, in order."""
    out = []
    for name in message.__dataclass_fields__:
        if name == "__msgtype__":
            continue
        value = getattr(message, name)
        if hasattr(value, "__msgtype__"):
            out.extend(flatten(value))
        elif isinstance(value, list):
            out.append(len(value))
            for item in value:
                out.extend(flatten(item))
        elif isinstance(value, np.ndarray | tuple):
            out.append(len(value))
            out.extend(np.asarray(value).tolist())
        else:
            out.append(value)
    return out


@pytest.mark.parametrize("distribution", sorted(STORES))
@pytest.mark.parametrize("ros_type", sorted(TYPES))
def test_each_type_has_its_ros2_name_and_fields_in_order(ros_type, distribution):
    STORE = STORES[distribution]
    kind = TYPES[ros_type]
    package, _, name = ros_type.split("/")
    assert kind.__idl_typename__ == f"{package}::msg::dds_::{name}_"
    ours = [f for f in kind.__dataclass_fields__]
    assert ours == [f for f, _ in STORE.fielddefs[ros_type][1]], ros_type


@pytest.mark.parametrize("distribution", sorted(STORES))
@pytest.mark.parametrize("ros_type", sorted(TYPES))
@settings(max_examples=25)
@given(seed=st.integers(0, 2**32 - 1))
def test_the_bytes_are_ros2s_both_ways(ros_type, distribution, seed):
    STORE = STORES[distribution]
    rng = np.random.default_rng(seed)
    message = random_message(STORE, ros_type, rng)
    theirs = STORE.serialize_cdr(message, ros_type)
    ours = TYPES[ros_type].deserialize(bytes(theirs))
    again = ours.serialize()
    assert bytes(again) == bytes(theirs)
    back = STORE.deserialize_cdr(again, ros_type)
    np.testing.assert_array_equal(
        np.array(flatten(back), dtype=object), np.array(flatten(message), dtype=object)
    )


def test_topic_and_type_names_are_mangled_as_ros2_does_and_bad_ones_refused():
    assert dds_topic_name("/phantom/pose") == "rt/phantom/pose"
    assert (
        dds_type_name("geometry_msgs/msg/PoseStamped") == "geometry_msgs::msg::dds_::PoseStamped_"
    )
    for bad in ("phantom/pose", "/", "/a//b", ""):
        with pytest.raises(ValueError, match="topic"):
            dds_topic_name(bad)
    for bad in ("geometry_msgs/PoseStamped", "geometry_msgs/srv/X", "a/msg/"):
        with pytest.raises(ValueError, match="ros_type"):
            dds_type_name(bad)
