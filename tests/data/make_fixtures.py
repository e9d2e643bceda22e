#!/usr/bin/env python3
"""Generate the small recording fixtures that the yopo recording tests decode.

The files are written by independent, real writers (not by yopo):
  * PyPI `rosbags` (rosbag2 MCAP storage writer, rosbag1 writer, ROS 2 Humble / ROS 1 Noetic
    typestores and their CDR / ROS 1 serializers),
  * PyPI `mcap` (the Foxglove Python writer) for the variants rosbags cannot write: big-endian
    CDR in an unchunked file, and ROS 1-serialized messages in an lz4-chunked MCAP.

Run from anywhere (needs `pip install rosbags mcap`):
    python3 tests/data/make_fixtures.py
Check that an MCAP written by `yopo record` reads with these independent readers
(Foxglove's `mcap` reader + rosbags' CDR deserializer), printing a summary per topic:
    python3 tests/data/make_fixtures.py --check FILE.mcap
The outputs are committed so that CI needs no Python. Each file is < 200 KB.

Documented content (the Rust tests recompute these values independently):
  Every recording holds N_FRAMES = 3 frames i = 0, 1, 2 at log time T0 + i * 100 ms, where
  T0 = 1_700_000_000 s. Header stamps equal log times.
  * `/camera/depth/image_rect_raw`  sensor_msgs/Image 16UC1, W x H = 8 x 6, frame_id
    "camera_depth_optical_frame", depth mm (r, c) = 500 + 100*i + 10*r + c, except pixel (2, 3)
    which is 0 (invalid). Frame 1 has step = 2*W + 4 (4 padding bytes per row, value 0xAB);
    frame 2 is big-endian (is_bigendian = 1, pixels stored big-endian).
  * `/camera/depth/metric`  sensor_msgs/Image 32FC1, 8 x 6, depth m (r, c) =
    0.5 + 0.1*i + 0.01*r + 0.001*c (as float32), except (0, 0) = NaN and (5, 7) = +Inf.
  * `/camera/color/image_raw`  sensor_msgs/Image rgb8 4 x 2 (not depth: readers must skip it).
  * `/camera/depth/camera_info`  sensor_msgs/CameraInfo 8 x 6, plumb_bob,
    D = [0.1, -0.2, 0.001, 0.002, 0.0], K = [4, 0, 3.5, 0, 4, 2.5, 0, 0, 1].
  * `/odom`  nav_msgs/Odometry, frame "odom", child "base_link", position (1+i, 2, 3),
    orientation (x, y, z, w) = (0, 0, sin(a/2), cos(a/2)) with a = 0.1*i rad,
    twist linear (0.5*i, 0.25, -0.125), angular (0.01, 0.02, 0.03*i).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Bag2Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.typesys import Stores, get_typestore

HERE = Path(__file__).resolve().parent
N_FRAMES = 3
W, H = 8, 6
T0 = 1_700_000_000 * 1_000_000_000
DT = 100_000_000

TOPIC_MM = '/camera/depth/image_rect_raw'
TOPIC_M = '/camera/depth/metric'
TOPIC_RGB = '/camera/color/image_raw'
TOPIC_INFO = '/camera/depth/camera_info'
TOPIC_ODOM = '/odom'


def t_ns(i: int) -> int:
    return T0 + i * DT


def depth_mm(i: int) -> np.ndarray:
    r, c = np.mgrid[0:H, 0:W]
    d = (500 + 100 * i + 10 * r + c).astype(np.uint16)
    d[2, 3] = 0
    return d


def depth_m(i: int) -> np.ndarray:
    r, c = np.mgrid[0:H, 0:W]
    d = (0.5 + 0.1 * i + 0.01 * r + 0.001 * c).astype(np.float32)
    d[0, 0] = np.nan
    d[5, 7] = np.inf
    return d


def image_bytes_mm(i: int) -> tuple[bytes, int, int]:
    """(data, step, is_bigendian) of the 16UC1 frame i."""
    d = depth_mm(i)
    if i == 1:
        step = 2 * W + 4
        rows = [d[r].astype('<u2').tobytes() + b'\xab' * 4 for r in range(H)]
        return b''.join(rows), step, 0
    if i == 2:
        return d.astype('>u2').tobytes(), 2 * W, 1
    return d.astype('<u2').tobytes(), 2 * W, 0


def make_messages(ts, ros1: bool):
    """Yield (topic, msgtype, log_time_ns, message) in time order."""
    header_t = ts.types['std_msgs/msg/Header']
    time_t = ts.types['builtin_interfaces/msg/Time']
    image_t = ts.types['sensor_msgs/msg/Image']
    info_t = ts.types['sensor_msgs/msg/CameraInfo']
    roi_t = ts.types['sensor_msgs/msg/RegionOfInterest']
    odom_t = ts.types['nav_msgs/msg/Odometry']
    pwc_t = ts.types['geometry_msgs/msg/PoseWithCovariance']
    pose_t = ts.types['geometry_msgs/msg/Pose']
    point_t = ts.types['geometry_msgs/msg/Point']
    quat_t = ts.types['geometry_msgs/msg/Quaternion']
    twc_t = ts.types['geometry_msgs/msg/TwistWithCovariance']
    twist_t = ts.types['geometry_msgs/msg/Twist']
    vec_t = ts.types['geometry_msgs/msg/Vector3']

    def header(i: int, frame: str, seq: int):
        t = t_ns(i)
        stamp = time_t(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000)
        if ros1:
            return header_t(seq=seq, stamp=stamp, frame_id=frame)
        return header_t(stamp=stamp, frame_id=frame)

    d_coeffs = np.array([0.1, -0.2, 0.001, 0.002, 0.0], dtype=np.float64)
    k = np.array([4.0, 0, 3.5, 0, 4.0, 2.5, 0, 0, 1], dtype=np.float64)
    r_mat = np.array([1.0, 0, 0, 0, 1, 0, 0, 0, 1], dtype=np.float64)
    p = np.array([4.0, 0, 3.5, 0, 0, 4.0, 2.5, 0, 0, 0, 1, 0], dtype=np.float64)
    cov = np.zeros(36, dtype=np.float64)
    optical = 'camera_depth_optical_frame'

    for i in range(N_FRAMES):
        t = t_ns(i)
        data, step, big = image_bytes_mm(i)
        yield TOPIC_MM, 'sensor_msgs/msg/Image', t, image_t(
            header=header(i, optical, i), height=H, width=W, encoding='16UC1',
            is_bigendian=big, step=step, data=np.frombuffer(data, dtype=np.uint8))
        yield TOPIC_M, 'sensor_msgs/msg/Image', t, image_t(
            header=header(i, optical, i), height=H, width=W, encoding='32FC1',
            is_bigendian=0, step=4 * W,
            data=np.frombuffer(depth_m(i).astype('<f4').tobytes(), dtype=np.uint8))
        yield TOPIC_RGB, 'sensor_msgs/msg/Image', t, image_t(
            header=header(i, 'camera_color_optical_frame', i), height=2, width=4,
            encoding='rgb8', is_bigendian=0, step=12,
            data=np.arange(24, dtype=np.uint8))
        info_kwargs = dict(
            header=header(i, optical, i), height=H, width=W, distortion_model='plumb_bob',
            binning_x=0, binning_y=0,
            roi=roi_t(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
        if ros1:
            info_kwargs.update(D=d_coeffs, K=k, R=r_mat, P=p)
        else:
            info_kwargs.update(d=d_coeffs, k=k, r=r_mat, p=p)
        yield TOPIC_INFO, 'sensor_msgs/msg/CameraInfo', t, info_t(**info_kwargs)
        a = 0.1 * i
        yield TOPIC_ODOM, 'nav_msgs/msg/Odometry', t, odom_t(
            header=header(i, 'odom', i), child_frame_id='base_link',
            pose=pwc_t(pose=pose_t(position=point_t(x=1.0 + i, y=2.0, z=3.0),
                                   orientation=quat_t(x=0.0, y=0.0, z=math.sin(a / 2),
                                                      w=math.cos(a / 2))),
                       covariance=cov),
            twist=twc_t(twist=twist_t(linear=vec_t(x=0.5 * i, y=0.25, z=-0.125),
                                      angular=vec_t(x=0.01, y=0.02, z=0.03 * i)),
                        covariance=cov))


def write_rosbag2_mcap(name: str, compressed: bool) -> None:
    """A rosbag2 directory with MCAP storage (zstd chunks when compressed)."""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    out = HERE / name
    if out.exists():
        for f in out.iterdir():
            f.unlink()
        out.rmdir()
    writer = Bag2Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
    if compressed:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        conns = {}
        for topic, msgtype, t, msg in make_messages(ts, ros1=False):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], t, ts.serialize_cdr(msg, msgtype))


def write_mcap_cdr_be_unchunked(name: str) -> None:
    """Big-endian CDR (encapsulation 00 00) in an MCAP without chunks or index."""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    with open(HERE / name, 'wb') as f:
        w = McapWriter(f, use_chunking=False, compression=CompressionType.NONE)
        w.start(profile='ros2', library='make_fixtures.py (mcap-python)')
        chans = {}
        for topic, msgtype, t, msg in make_messages(ts, ros1=False):
            if topic not in chans:
                text, _ = ts.generate_msgdef(msgtype, ros_version=2)
                sid = w.register_schema(msgtype, 'ros2msg', text.encode())
                chans[topic] = w.register_channel(topic, 'cdr', sid)
            data = bytes(ts.serialize_cdr(msg, msgtype, little_endian=False))
            w.add_message(chans[topic], log_time=t, data=data, publish_time=t)
        w.finish()


def write_mcap_ros1_lz4(name: str) -> None:
    """ROS 1-serialized messages in an lz4-chunked MCAP (as converted ROS 1 data looks)."""
    ts = get_typestore(Stores.ROS1_NOETIC)
    with open(HERE / name, 'wb') as f:
        w = McapWriter(f, compression=CompressionType.LZ4, chunk_size=2048)
        w.start(profile='ros1', library='make_fixtures.py (mcap-python)')
        chans = {}
        for topic, msgtype, t, msg in make_messages(ts, ros1=True):
            if topic not in chans:
                text, _ = ts.generate_msgdef(msgtype, ros_version=1)
                ros1_name = msgtype.replace('/msg/', '/')
                sid = w.register_schema(ros1_name, 'ros1msg', text.encode())
                chans[topic] = w.register_channel(topic, 'ros1', sid)
            data = bytes(ts.serialize_ros1(msg, msgtype))
            w.add_message(chans[topic], log_time=t, data=data, publish_time=t)
        w.finish()


def write_rosbag1(name: str, compression) -> None:
    ts = get_typestore(Stores.ROS1_NOETIC)
    out = HERE / name
    out.unlink(missing_ok=True)
    writer = Bag1Writer(out)
    if compression is not None:
        writer.set_compression(compression)
    with writer:
        conns = {}
        for topic, msgtype, t, msg in make_messages(ts, ros1=True):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], t, ts.serialize_ros1(msg, msgtype))


def check(path: str) -> None:
    """Read an MCAP with mcap-python and deserialize every message with rosbags."""
    from mcap.reader import make_reader

    ts = get_typestore(Stores.ROS2_HUMBLE)
    counts: dict[str, int] = {}
    with open(path, 'rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        assert header.profile == 'ros2', header.profile
        for schema, channel, message in reader.iter_messages():
            assert channel.message_encoding == 'cdr', channel.message_encoding
            assert schema.encoding == 'ros2msg', schema.encoding
            msg = ts.deserialize_cdr(message.data, schema.name)
            key = f'{channel.topic} [{schema.name}]'
            if counts.get(key, 0) == 0:
                if schema.name == 'sensor_msgs/msg/Image' and msg.encoding in ('16UC1', '32FC1'):
                    bpp = 2 if msg.encoding == '16UC1' else 4
                    assert msg.step == msg.width * bpp and len(msg.data) == msg.step * msg.height
                    dt = '<u2' if bpp == 2 else '<f4'
                    px = np.frombuffer(msg.data.tobytes(), dtype=dt)
                    print(f'{key}: {msg.width}x{msg.height} {msg.encoding} '
                          f'centre {px[(msg.height // 2) * msg.width + msg.width // 2]}')
                elif schema.name == 'nav_msgs/msg/Odometry':
                    p = msg.pose.pose.position
                    print(f'{key}: first position ({p.x:.3f}, {p.y:.3f}, {p.z:.3f})')
                elif schema.name == 'sensor_msgs/msg/CameraInfo':
                    print(f'{key}: K = {[float(x) for x in msg.k]}')
            counts[key] = counts.get(key, 0) + 1
    for k, v in sorted(counts.items()):
        print(f'{k}: {v} messages')
    # rosbags' own reader (bare .mcap file or rosbag2 directory with metadata.yaml).
    from rosbags.rosbag2 import Reader

    with Reader(Path(path).parent if Path(path).parent.joinpath('metadata.yaml').exists()
                else path) as bag:
        n = sum(1 for _ in bag.messages())
        topics = sorted((c.topic, c.msgtype, c.msgcount) for c in bag.connections)
        print(f'rosbags Reader: {n} messages, {bag.duration} ns, topics {topics}')


def main() -> None:
    import sys

    if len(sys.argv) == 3 and sys.argv[1] == '--check':
        check(sys.argv[2])
        return
    write_rosbag2_mcap('ros2_zstd', compressed=True)
    write_rosbag2_mcap('ros2_plain', compressed=False)
    write_mcap_cdr_be_unchunked('ros2_cdr_be_unchunked.mcap')
    write_mcap_ros1_lz4('ros1_in_mcap_lz4.mcap')
    write_rosbag1('ros1_plain.bag', None)
    write_rosbag1('ros1_bz2.bag', Bag1Writer.CompressionFormat.BZ2)
    write_rosbag1('ros1_lz4.bag', Bag1Writer.CompressionFormat.LZ4)
    for p in sorted(HERE.rglob('*')):
        if p.is_file() and p.suffix != '.py':
            size = p.stat().st_size
            assert size < 200_000, p
            print(f'{p.relative_to(HERE)}: {size} bytes')


if __name__ == '__main__':
    main()
