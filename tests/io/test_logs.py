"""Logs every strict reader accepts, one file per condition, nothing overwritten."""

import json
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from safeteleop.config.scenario import load_scenario
from safeteleop.io.foxglove import ARROW_M_PER_MS2
from safeteleop.io.recording import (
    CONTROL_FIELDS,
    CONTROL_SCHEMA,
    McapRecorder,
    encode,
    read_log,
    strict_json,
)
from safeteleop.loop.station import ControlStep
from safeteleop.study.reproduce import log_names, reproduce
from tests.scenarios import MINIMAL


def refuse_constants(name):
    raise ValueError(f"not JSON: {name}")


#: The vector fields of a control step: ``step`` gives each of them ``[value, 0]``.
VECTORS = ("p", "v", "x2d", "u_ref", "u_cbf", "F_ref", "F", "d_m", "force_n")


def step(t, value):
    vector = np.array([value, 0.0])
    return ControlStep(t=t, energy=value, h=np.array([value]), **dict.fromkeys(VECTORS, vector))


def test_non_finite_numbers_are_null_and_named(tmp_path):
    path = tmp_path / "nan.mcap"
    with McapRecorder(path) as log:
        log.control(step(0.0, float("nan")))
        log.control(step(0.05, float("inf")))
        log.control(step(0.1, 1.5))
        log.servo(0.1, np.array([np.nan, 0.0]), np.zeros(2))
    with path.open("rb") as stream:
        raw = [
            json.loads(message.data, parse_constant=refuse_constants)
            for _, _, message in make_reader(stream).iter_messages()
        ]
    first, second, third, servo = raw
    assert first["energy"] is None and first["p"] == [None, 0.0]
    assert set(first["nonfinite"]) == {"energy", "h", *VECTORS}  # each field it made non-finite
    assert second["F"] == [None, 0.0] and "F" in second["nonfinite"]
    assert "nonfinite" not in third and third["energy"] == 1.5
    assert servo["nonfinite"] == ["d_m"]
    assert "nonfinite" in CONTROL_SCHEMA["properties"]
    messages, _ = read_log(path)  # and the package reads them back as NaN
    assert np.isnan(np.array(messages["/control"][0]["p"], dtype=float)[0])


def test_strict_json_never_writes_nan_tokens():
    text = strict_json({"a": [1.0, float("nan")], "b": {"c": float("-inf")}, "d": 2})
    assert json.loads(text, parse_constant=refuse_constants) == {
        "a": [1.0, None],
        "b": {"c": None},
        "d": 2,
    }


def test_labels_that_share_a_slug_get_their_own_files():
    names = log_names(["A B", "a-b", "a_b", "flight", "L2 k=1 E_max=0.05"])
    assert names == {
        "A B": "a_b",
        "a-b": "a_b_2",
        "a_b": "a_b_3",
        "flight": "flight_2",
        "L2 k=1 E_max=0.05": "l2_k1_e_max0p05",
    }
    assert len(set(names.values())) == len(names)


@pytest.mark.slow
def test_reproduce_keeps_every_condition_of_colliding_labels(tmp_path):
    path = tmp_path / "two.toml"
    path.write_text(
        MINIMAL.replace(
            '[[conditions]]\nmethod = "l2"\n',
            '[[conditions]]\nmethod = "l2"\nlabel = "A B"\n'
            '[[conditions]]\nmethod = "raw"\nlabel = "a-b"\n',
        )
    )
    scenario = load_scenario(path)
    reproduce(scenario, tmp_path / "out")
    for evaluation in ("closed_loop", "shadow"):
        files = sorted(p.name for p in (tmp_path / "out" / "logs" / evaluation).glob("*.mcap"))
        conditions = {
            read_log(tmp_path / "out" / "logs" / evaluation / name)[1].get("condition")
            for name in files
            if name != "flight.mcap"
        }
        assert conditions == {c.label for c in scenario.conditions} >= {"A B", "a-b"}, files
        assert len(files) == len(conditions) + (evaluation == "shadow")
    metrics = json.loads(
        (tmp_path / "out" / "metrics.json").read_text(), parse_constant=refuse_constants
    )
    assert set(metrics["closed_loop"]) >= {"A B", "a-b"}


def test_a_signal_while_a_log_is_finished_waits_until_it_has_its_name(tmp_path, monkeypatch):
    """SIGINT or SIGTERM while the index is written: held, then delivered as before."""
    import signal

    from mcap.writer import Writer

    def terminate(signum, _frame):
        raise TimeoutError(f"signal {signum}")  # any handler: it must run, after the rename

    previous = signal.signal(signal.SIGTERM, terminate)
    interrupt = signal.getsignal(signal.SIGINT)
    finish = Writer.finish

    def finish_signalled(writer):
        signal.raise_signal(signal.SIGINT)
        signal.raise_signal(signal.SIGTERM)
        assert not path.exists()  # neither handler has run yet
        finish(writer)

    monkeypatch.setattr(Writer, "finish", finish_signalled)
    path = tmp_path / "held.mcap"
    try:
        recorder = McapRecorder(path)
        recorder.control(step(0.0, 1.0))
        try:
            recorder.close()
        except KeyboardInterrupt:  # the first signal caught is the one delivered
            pass
        else:
            raise AssertionError("the held SIGINT was not delivered")
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert signal.getsignal(signal.SIGINT) is interrupt
    assert path.exists() and not path.with_name("held.mcap.part").exists()
    messages, _ = read_log(path)
    assert len(messages["/control"]) == 1


class Tripwire:
    """A log's stream that, once armed, does ``trip()`` before its ``at``-th next write."""

    def __init__(self, stream, trip, at=1):
        self.stream, self.trip, self.at, self.armed, self.count = stream, trip, at, False, 0

    def write(self, data):
        if self.armed:
            self.count += 1
            if self.count == self.at:
                self.armed, self.count = False, 0
                self.trip()
        return self.stream.write(data)

    def __getattr__(self, name):
        return getattr(self.stream, name)


def write_until_a_chunk_is_flushed(recorder, tripwire):
    """Write control messages, the tripwire armed, until it has tripped."""
    tripwire.armed = True
    while tripwire.armed:
        recorder.control(step(0.01 * recorder._sequence, 1.0))


@pytest.mark.parametrize("handler", ["_interrupt", "_terminate"])
def test_ctrl_c_in_the_middle_of_a_record_waits_for_the_record(tmp_path, handler):
    """A signal while a chunk is flushed (the index already updated, the bytes not yet
    on disk) comes after the write: the log is complete with every message written."""
    import signal

    from safeteleop.apps import signals

    signum = signal.SIGINT if handler == "_interrupt" else signal.SIGTERM
    previous = signal.signal(signum, getattr(signals, handler))
    path = tmp_path / "cut.mcap"
    try:
        recorder = McapRecorder(path)
        tripwire = Tripwire(recorder._writer._Writer__stream, lambda: signal.raise_signal(signum))
        recorder._writer._Writer__stream = tripwire
        with pytest.raises(KeyboardInterrupt):
            try:
                write_until_a_chunk_is_flushed(recorder, tripwire)
            finally:
                written = recorder._sequence
        recorder.close()
    finally:
        signal.signal(signum, previous)
        signals.RECEIVED.clear()
    messages, _ = read_log(path)  # complete: summary and footer
    assert len(messages["/control"]) == written > 100  # the interrupted one included


@pytest.mark.parametrize("at", [1, 2, 3])
def test_a_write_that_fails_midway_leaves_a_complete_log_of_what_reached_the_file(tmp_path, at):
    """Whatever breaks a write inside the writer (here the disk, at the ``at``-th write of
    a chunk's flush: before the chunk, before its index, after both), the log under its
    name is complete and holds each message that reached the file once: the chunks on
    disk, recovered as ``log repair`` does — not an index pointing at nothing, nor a chunk
    written again by the summary."""
    path = tmp_path / "torn.mcap"
    recorder = McapRecorder(path)
    trips = []

    def trip():
        if trips:
            raise OSError("disk full")
        trips.append(1)  # the first flush goes through

    tripwire = Tripwire(recorder._writer._Writer__stream, trip)
    recorder._writer._Writer__stream = tripwire
    write_until_a_chunk_is_flushed(recorder, tripwire)
    tripwire.at = at
    with pytest.raises(OSError, match="disk full"):
        write_until_a_chunk_is_flushed(recorder, tripwire)
    torn = recorder._sequence + 1  # the message whose write broke, in its chunk
    recorder.close()
    assert not path.with_name("torn.mcap.part").exists()
    messages, _ = read_log(path)
    times = [m["t"] for m in messages["/control"]]
    assert len(times) == len(set(times))  # each once
    # The first chunk is on disk whatever happened; the second once its bytes were written.
    assert len(times) > 100 and (len(times) == torn) == (at == 3), (at, len(times), torn)


def test_logs_a_signal_left_open_are_finished_on_the_way_out(tmp_path):
    from safeteleop.io.recording import finish_open_logs

    finish_open_logs()
    kept = McapRecorder(tmp_path / "left.mcap")  # as if a signal came before ``with``
    kept.servo(0.0, np.zeros(2), np.zeros(2))
    with McapRecorder(tmp_path / "done.mcap"):
        pass
    assert finish_open_logs() == 1
    assert finish_open_logs() == 0 and kept.closed
    messages, _ = read_log(tmp_path / "left.mcap")
    assert len(messages["/servo"]) == 1
    assert not list(tmp_path.glob("*.part"))


def foxglove_messages(path):
    """Decode the Foxglove channels with the maintained schema classes; return them."""
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    kinds = {
        "foxglove.SceneUpdate": SceneUpdate,
        "foxglove.FrameTransform": FrameTransform,
        "foxglove.CompressedImage": CompressedImage,
    }
    decoded = {"/foxglove/scene": [], "/foxglove/tf": [], "/foxglove/fpv": [], "/control": []}
    with path.open("rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages(log_time_order=True):
            if channel.topic not in decoded:
                continue
            if channel.message_encoding == "protobuf":
                assert schema.encoding == "protobuf" and schema.name in kinds
                decoded[channel.topic].append(
                    (message.log_time, kinds[schema.name].FromString(message.data))
                )
            else:
                decoded[channel.topic].append((message.log_time, json.loads(message.data)))
    return decoded


def check_foxglove_log(path, scenario, before_ns):
    decoded = foxglove_messages(path)
    control = decoded["/control"]
    origin = int(read_log(path)[1]["log_time_origin_ns"])
    assert before_ns <= origin <= time.time_ns()  # the wall clock, not 1970
    for log_time, message in control:
        assert log_time == origin + round(message["t"] * 1e9)  # simulation time kept
    _, first = decoded["/foxglove/scene"][0]
    (obstacles,) = first.entities
    assert obstacles.id == "obstacles" and obstacles.frame_id == "world"
    (wall,) = obstacles.cubes  # the paper's wall, y = 4
    assert wall.pose.position.y == pytest.approx(4.0)
    normal = Rotation.from_quat(
        [
            wall.pose.orientation.x,
            wall.pose.orientation.y,
            wall.pose.orientation.z,
            wall.pose.orientation.w,
        ]
    ).apply([1.0, 0.0, 0.0])
    np.testing.assert_allclose(normal, [0.0, -1.0, 0.0], atol=1e-12)
    transforms = decoded["/foxglove/tf"]
    assert len(transforms) == len(control)
    for (stamp, transform), (_, step) in zip(transforms, control, strict=True):
        assert transform.child_frame_id == "uav" and transform.parent_frame_id == "world"
        assert transform.timestamp.ToNanoseconds() == stamp
        assert [transform.translation.x, transform.translation.y] == pytest.approx(step["p"])
    updates = [m for _, m in decoded["/foxglove/scene"][1:]]
    assert len(updates) == len(control)
    longest = 0.0
    for update, (_, step) in zip(updates, control, strict=True):
        (uav,) = update.entities
        lengths = sorted(a.shaft_length + a.head_length for a in uav.arrows)
        norms = sorted(
            x
            for x in (np.linalg.norm(step["F"]), np.linalg.norm(step["F_ref"]))
            if x * ARROW_M_PER_MS2 > 1e-6
        )
        np.testing.assert_allclose(lengths, np.array(norms) * ARROW_M_PER_MS2, rtol=1e-9)
        longest = max(longest, *lengths, 0.0)
    assert longest > 0.2  # arrows one can see
    assert len(read_log(path)[0]["/control"]) == len(control)  # the JSON reader unharmed


@pytest.mark.slow
def test_reproduce_logs_carry_foxglove_schemas_with_epoch_times(tmp_path):
    scenario = load_scenario().shortened(12.0)
    before = time.time_ns()
    reproduce(scenario, tmp_path)
    check_foxglove_log(tmp_path / "logs" / "closed_loop" / "l2_k1_e_max0.mcap", scenario, before)


@pytest.mark.slow
def test_a_live_flight_log_carries_foxglove_schemas(tmp_path):
    from safeteleop.apps.live.session import LiveSession

    scenario = load_scenario()
    before = time.time_ns()
    session = LiveSession(
        scenario,
        "point",
        scenario.condition("L2 k=1 E_max=0"),
        "operator",
        tmp_path / "flight.mcap",
    )
    session.run(duration=12.0)
    check_foxglove_log(tmp_path / "flight.mcap", scenario, before)
    assert session.collision_summary() == "none" and not session.status()["colliding"]
    assert "/collisions" not in read_log(tmp_path / "flight.mcap")[0]


@pytest.mark.slow
def test_a_collision_is_said_on_the_status_in_the_log_and_in_the_summary(tmp_path):
    """The passivity cue lets the operator fly into the paper's wall: every place says so."""
    import dataclasses

    from safeteleop.apps.live.session import LiveSession
    from safeteleop.loop.operator import IntentionPlan

    paper = load_scenario()
    push = 0.9 * paper.device.workspace_half_m[1]  # stylus pushed forward, and held
    scenario = dataclasses.replace(
        paper,
        plan=IntentionPlan(
            np.array([0.0, 0.5, 30.0]), np.array([[0.0, 0.0], [0.0, push], [0.0, push]])
        ),
    )
    session = LiveSession(
        scenario, "point", scenario.condition("passivity k=1"), "operator", tmp_path / "crash.mcap"
    )
    session.run(duration=8.0)
    status = session.status()
    assert status["collisions"] >= 1 and status["deepest_m"] > 0.05
    onset, deepest, _ = session.collisions[0]
    assert 1.0 < onset < 8.0
    assert session.collision_summary().startswith(f"{len(session.collisions)} (deepest")
    messages, _ = read_log(tmp_path / "crash.mcap")
    events = messages["/collisions"]
    assert events[0]["active"] and events[0]["t"] == pytest.approx(onset)
    control = messages["/control"]
    inside = [c["t"] for c in control if min(c["h"]) < 0.0]
    assert inside and inside[0] == pytest.approx(onset)  # the first step inside
    assert max(-min(c["h"]) for c in control) == pytest.approx(deepest)
    from safeteleop.io.recording import read_summary

    assert read_summary(tmp_path / "crash.mcap")["collisions"][0]["t"] == pytest.approx(onset)


def check_fpv_frames(path, size, at_least):
    """The log's first-person frames decode as JPEG of the camera's size, in time order."""
    import io

    from PIL import Image

    frames = foxglove_messages(path)["/foxglove/fpv"]
    assert len(frames) >= at_least
    stamps = [stamp for stamp, _ in frames]
    assert stamps == sorted(stamps)
    for stamp, frame in frames:
        assert frame.format == "jpeg" and frame.frame_id == "fpv"
        assert frame.timestamp.ToNanoseconds() == stamp
        picture = np.asarray(Image.open(io.BytesIO(frame.data)))
        assert picture.shape == (size[1], size[0], 3) and picture.std() > 5.0


def test_a_filmed_mujoco_run_logs_its_first_person_frames(tmp_path):
    from safeteleop.study.reproduce import _film

    scenario = load_scenario().shortened(1.0).for_plant("mujoco")
    plant = scenario.plant("mujoco")
    _film(
        scenario,
        scenario.condition("L2 k=1 E_max=0"),
        plant,
        tmp_path / "run.mcap",
        "shadow",
        tmp_path / "run.mp4",
        fps=10.0,
    )
    check_fpv_frames(tmp_path / "run.mcap", plant.camera_size, at_least=10)


@pytest.mark.slow
def test_the_page_process_logs_the_first_person_frames_of_a_live_mujoco_flight(tmp_path):
    import threading

    from safeteleop.apps.live import LiveSession, PageProcess

    scenario = load_scenario()
    session = LiveSession(
        scenario,
        "mujoco",
        scenario.condition("L2 k=1 E_max=0"),
        "operator",
        tmp_path / "flight.mcap",
    )
    page = PageProcess(session)  # the 3D view on: its process renders the frames
    loop = threading.Thread(target=session.run, kwargs={"duration": 6.0})
    loop.start()
    loop.join()
    page.close()
    check_fpv_frames(tmp_path / "flight.mcap", session.plant.camera_size, at_least=10)


def test_a_signal_is_not_deferred_by_a_write_on_another_thread(tmp_path):
    """The live loop writes its log at 1 kHz on a thread of its own: Ctrl-C must still
    reach the main thread at once (only the main thread's own writes can be cut, and only
    those hold a signal back; a deferred one would find the next write under way)."""
    import signal
    import threading

    from safeteleop.apps import signals

    recorder = McapRecorder(tmp_path / "busy.mcap")
    stop = threading.Event()

    recorder.control(step(0.0, 1.0))
    data = encode({"t": 0.0, "energy": 0.0, **{name: [0.0] * 64 for name in CONTROL_FIELDS}})

    def busy():  # writes back to back: a write is under way nearly all the time
        stamp = recorder.origin_ns
        while not stop.is_set():
            stamp += 1_000_000
            recorder._raw("/control", stamp, data)

    writer = threading.Thread(target=busy)
    previous = signal.signal(signal.SIGINT, signals._interrupt)
    writer.start()
    finished = threading.Event()
    try:
        time.sleep(0.2)
        with pytest.raises(KeyboardInterrupt):
            deadline = time.monotonic() + 10.0
            signal.raise_signal(signal.SIGINT)
            while time.monotonic() < deadline:  # as fly's main thread waits on its loop
                finished.wait(timeout=0.2)
        assert time.monotonic() < deadline
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a signal still deferred lands here
        stop.set()
        writer.join()
        signal.signal(signal.SIGINT, previous)
        signals.RECEIVED.clear()
        recorder.close()
    messages, _ = read_log(tmp_path / "busy.mcap")
    assert len(messages["/control"]) > 10
