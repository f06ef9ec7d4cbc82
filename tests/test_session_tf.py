"""The session recorder's /tf: each pose the drivers publish on the rig's pose channel reaches
the recording followed by its transform, at the pose's (kept monotonic) log time."""

from __future__ import annotations

from pathlib import Path

from dflog.recording.messages import ULTRASOUND, PoseStamped, Range
from dflog.recording.reader import open_recording
from dflog.recording.writer import RecordingWriter
from recorders.session import SessionSink, WriterThread

T0 = 1_700_000_000 * 10**9


def test_each_pose_is_written_with_its_tf(tmp_path: Path) -> None:
    sink, failures = SessionSink(), []
    with RecordingWriter(tmp_path / "s.mcap") as writer:
        thread = WriterThread(writer, sink, failures.append, "/pose", "base_link")
        thread.start()
        sink.publish("/pose", PoseStamped.planar(T0, "map", 1.0, 2.0, 0.5), T0 + 10)
        sink.publish("/sonar/s1", Range(T0, "sonar_s1", ULTRASOUND, 0.5, 0.1, 5.0, 1.5), T0 + 20)
        # a pose that arrives with an earlier host time is logged at the previous one, its
        # /tf with it
        sink.publish("/pose", PoseStamped.planar(T0 + 5, "map", 1.5, 2.0, 0.6), T0 + 5)
        sink.publish("/pose/other", PoseStamped.planar(T0 + 30, "map", 9.0, 9.0, 0.0), T0 + 30)
        thread.finish()
    assert not failures
    assert thread.written == {"/pose": 2, "/tf": 2, "/sonar/s1": 1, "/pose/other": 1}
    rec = open_recording(tmp_path / "s.mcap")
    tfs = [(log_ns, tf.transforms) for _, log_ns, tf in rec.messages(["/tf"])]
    assert [(log_ns, t.frame_id, t.child_frame_id, t.stamp_ns, t.x, t.y)
            for log_ns, (t,) in tfs] == [(T0 + 10, "map", "base_link", T0, 1.0, 2.0),
                                         (T0 + 10, "map", "base_link", T0 + 5, 1.5, 2.0)]
    poses = rec.poses()
    assert poses["log_time_ns"].to_list() == [T0 + 10, T0 + 10]
    assert [t.qz for _, (t,) in tfs] == [PoseStamped.planar(0, "", 0, 0, yaw).qz
                                         for yaw in (0.5, 0.6)]
