#!/usr/bin/env python3
"""Fixture bags for the ROS 2 bag reader, written with `rosbags` (independent of our code).

Rerun (from the repository root; needs `pip install rosbags numpy`):

    python3 examples/pipeline/tests/data/make_bags.py

It rewrites, under examples/pipeline/tests/data/:

- ouster_bag/        a rosbag2 directory (metadata.yaml + .mcap): an organised Ouster-style
                     cloud (fields in odd order, uint32 `t` in ns, padding inside points and at
                     the end of rows, NaN points) on /ouster/points in frame os_lidar; /tf
                     odom -> base_link at 10 Hz (moving and turning: interpolation), /tf_static
                     base_link -> os_sensor -> os_lidar (a chain of two static transforms);
                     /collision std_msgs/Bool.
- ouster_expected.csv every finite point of ouster_bag in odom, computed here (lerp + slerp
                     per edge, chain composition) with numpy: cloud,x,y,z,ox,oy,oz,time.
- velodyne_be.mcap   a bare MCAP file, every message big-endian CDR: a Velodyne-style cloud
                     (x y z intensity float32, ring uint16, time float32 s, is_bigendian data)
                     in frame velodyne; poses from nav_msgs/Odometry on /odom (no /tf), the
                     mount on /tf_static; /collision.
- velodyne_expected.csv likewise for velodyne_be.mcap.
- bad_cloud.mcap     one cloud whose data is shorter than row_step x height.

With `--check-ours BAG...` it writes nothing and instead reads bags that trav-pipeline wrote
(`simulate --format mcap`, `run --out-bag`) with rosbags, deserialising every message and
checking the clouds' fields, the tf frames and the QoS of /tf_static:

    trav-pipeline simulate --minutes 0.05 --format mcap --out /tmp/sim.mcap
    python3 examples/pipeline/tests/data/make_bags.py --check-ours /tmp/sim.mcap
"""

import shutil
import struct
import tempfile
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

HERE = Path(__file__).resolve().parent
ts = get_typestore(Stores.ROS2_HUMBLE)
T = ts.types
Time = T['builtin_interfaces/msg/Time']
Header = T['std_msgs/msg/Header']
PointField = T['sensor_msgs/msg/PointField']
PointCloud2 = T['sensor_msgs/msg/PointCloud2']
TransformStamped = T['geometry_msgs/msg/TransformStamped']
Transform = T['geometry_msgs/msg/Transform']
Vector3 = T['geometry_msgs/msg/Vector3']
Quaternion = T['geometry_msgs/msg/Quaternion']
TFMessage = T['tf2_msgs/msg/TFMessage']
Bool = T['std_msgs/msg/Bool']
Odometry = T['nav_msgs/msg/Odometry']
PoseWithCovariance = T['geometry_msgs/msg/PoseWithCovariance']
TwistWithCovariance = T['geometry_msgs/msg/TwistWithCovariance']
Pose = T['geometry_msgs/msg/Pose']
Point = T['geometry_msgs/msg/Point']
Twist = T['geometry_msgs/msg/Twist']

T0 = 1_700_000_000


def stamp(ns):
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def quat_yaw_pitch(yaw, pitch=0.0):
    """(x, y, z, w) of Rz(yaw) * Ry(pitch)."""
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    # q = qz * qy
    w = cy * cp
    x = -sy * sp
    y = cy * sp
    z = sy * cp
    return np.array([x, y, z, w])


def qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ])


def qrot(q, v):
    x, y, z, w = q
    u = np.array([x, y, z])
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def slerp(q0, q1, a):
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 1 - 1e-12:
        q = q0 + a * (q1 - q0)
        return q / np.linalg.norm(q)
    th = np.arccos(d)
    return (np.sin((1 - a) * th) * q0 + np.sin(a * th) * q1) / np.sin(th)


def compose(p, q):
    """p * q for (t, quat) pairs."""
    return (p[0] + qrot(p[1], q[0]), qmul(p[1], q[1]))


def interp(samples, t):
    """samples: list of (time_s, translation, quat), sorted; held within 0.05 s at the ends."""
    times = [s[0] for s in samples]
    if t <= times[0]:
        assert t >= times[0] - 0.05
        return samples[0][1], samples[0][2]
    if t >= times[-1]:
        assert t <= times[-1] + 0.05
        return samples[-1][1], samples[-1][2]
    i = int(np.searchsorted(times, t, side='right'))
    t0, p0, q0 = samples[i - 1]
    t1, p1, q1 = samples[i]
    a = (t - t0) / (t1 - t0)
    return p0 + a * (p1 - p0), slerp(q0, q1, a)


def transform_msg(ns, parent, child, tr, q):
    return TransformStamped(
        header=Header(stamp=stamp(ns), frame_id=parent),
        child_frame_id=child,
        transform=Transform(
            translation=Vector3(x=float(tr[0]), y=float(tr[1]), z=float(tr[2])),
            rotation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
        ),
    )


def robot_pose(k):
    """base_link in odom at sample k (10 Hz): driving a curve."""
    yaw = 0.3 * k
    return np.array([0.5 * k, 0.2 * k * k, 0.01 * k]), quat_yaw_pitch(yaw, 0.02 * k)


def write_expected(path, rows):
    with open(path, 'w') as f:
        f.write('cloud,x,y,z,ox,oy,oz,time\n')
        for r in rows:
            f.write(','.join(repr(float(v)) if i else str(v) for i, v in enumerate(r)) + '\n')


def ouster():
    out = HERE / 'ouster_bag'
    if out.exists():
        shutil.rmtree(out)
    samples = []
    with Writer(out, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        c_pts = w.add_connection('/ouster/points', PointCloud2.__msgtype__, typestore=ts)
        c_tf = w.add_connection('/tf', TFMessage.__msgtype__, typestore=ts)
        c_st = w.add_connection('/tf_static', TFMessage.__msgtype__, typestore=ts)
        c_col = w.add_connection('/collision', Bool.__msgtype__, typestore=ts)
        sensor = (np.array([0.2, 0.0, 0.6]), quat_yaw_pitch(0.0, 0.1))
        lidar = (np.array([0.0, 0.0, 0.036]), quat_yaw_pitch(np.pi, 0.0))
        st = TFMessage(transforms=[
            transform_msg(T0 * 10**9, 'base_link', 'os_sensor', *sensor),
            transform_msg(T0 * 10**9, 'os_sensor', 'os_lidar', *lidar),
        ])
        w.write(c_st, T0 * 10**9, ts.serialize_cdr(st, TFMessage.__msgtype__))
        for k in range(0, 6):
            ns = T0 * 10**9 + k * 100_000_000
            tr, q = robot_pose(k)
            samples.append((ns * 1e-9, tr, q))
            msg = TFMessage(transforms=[transform_msg(ns, 'odom', 'base_link', tr, q)])
            w.write(c_tf, ns, ts.serialize_cdr(msg, TFMessage.__msgtype__))
            w.write(c_col, ns, ts.serialize_cdr(Bool(data=k in (2, 3)), Bool.__msgtype__))
        # Fields in odd order; point_step 32 with padding; organised 3 x 4, 8 bytes of row
        # padding.
        fields = [
            PointField(name='t', offset=20, datatype=6, count=1),
            PointField(name='ring', offset=26, datatype=4, count=1),
            PointField(name='z', offset=8, datatype=7, count=1),
            PointField(name='intensity', offset=16, datatype=7, count=1),
            PointField(name='x', offset=0, datatype=7, count=1),
            PointField(name='reflectivity', offset=24, datatype=4, count=1),
            PointField(name='y', offset=4, datatype=7, count=1),
        ]
        rows = []
        height, width, step = 3, 4, 32
        row_step = width * step + 8
        for c, (stamp_ns) in enumerate([T0 * 10**9 + 50_000_000, T0 * 10**9 + 250_000_000]):
            data = bytearray()
            for r in range(height):
                for col in range(width):
                    x = np.float32(2.0 + col + 0.1 * r)
                    y = np.float32(-1.0 + 0.5 * r)
                    z = np.float32(0.25 * col - 0.3)
                    if (r, col) in ((1, 2),) or (c == 1 and (r, col) == (2, 0)):
                        x = np.float32('nan')
                    t_ns = col * 25_000_000 + r * 1_000  # columns 25 ms apart
                    p = struct.pack('<fff4xfIHH4x', x, y, z, 10.0 * r + col, t_ns, 7, r)
                    assert len(p) == step
                    data += p
                    if np.isfinite(x):
                        t = stamp_ns * 1e-9 + t_ns * 1e-9
                        b = interp(samples, t)
                        pose = compose(compose(b, sensor), lidar)
                        wp = pose[0] + qrot(pose[1], np.array([x, y, z], dtype=float))
                        rows.append((c, *wp, *pose[0], t))
                data += b'\xab' * 8
            msg = PointCloud2(
                header=Header(stamp=stamp(stamp_ns), frame_id='os_lidar'),
                height=height, width=width, fields=fields, is_bigendian=False,
                point_step=step, row_step=row_step,
                data=np.frombuffer(bytes(data), dtype=np.uint8), is_dense=False,
            )
            w.write(c_pts, stamp_ns + 100_000_000,
                    ts.serialize_cdr(msg, PointCloud2.__msgtype__))
    write_expected(HERE / 'ouster_expected.csv', rows)


def velodyne():
    tmp = Path(tempfile.mkdtemp()) / 'bag'
    samples = []
    with Writer(tmp, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        c_pts = w.add_connection('/velodyne_points', PointCloud2.__msgtype__, typestore=ts)
        c_od = w.add_connection('/odom', Odometry.__msgtype__, typestore=ts)
        c_st = w.add_connection('/tf_static', TFMessage.__msgtype__, typestore=ts)
        c_col = w.add_connection('/collision', Bool.__msgtype__, typestore=ts)
        mount = (np.array([-0.3, 0.1, 0.7]), quat_yaw_pitch(0.05, -0.2))
        be = dict(little_endian=False)
        st = TFMessage(transforms=[transform_msg(T0 * 10**9, 'base_link', 'velodyne', *mount)])
        w.write(c_st, T0 * 10**9, ts.serialize_cdr(st, TFMessage.__msgtype__, **be))
        for k in range(0, 4):
            ns = T0 * 10**9 + k * 100_000_000
            tr, q = robot_pose(k)
            samples.append((ns * 1e-9, tr, q))
            od = Odometry(
                header=Header(stamp=stamp(ns), frame_id='odom'),
                child_frame_id='base_link',
                pose=PoseWithCovariance(
                    pose=Pose(position=Point(x=float(tr[0]), y=float(tr[1]), z=float(tr[2])),
                              orientation=Quaternion(x=float(q[0]), y=float(q[1]),
                                                     z=float(q[2]), w=float(q[3]))),
                    covariance=np.zeros(36)),
                twist=TwistWithCovariance(twist=Twist(linear=Vector3(x=0.0, y=0.0, z=0.0),
                                                      angular=Vector3(x=0.0, y=0.0, z=0.0)),
                                          covariance=np.zeros(36)),
            )
            w.write(c_od, ns, ts.serialize_cdr(od, Odometry.__msgtype__, **be))
            w.write(c_col, ns, ts.serialize_cdr(Bool(data=k == 1), Bool.__msgtype__, **be))
        fields = [
            PointField(name='x', offset=0, datatype=7, count=1),
            PointField(name='y', offset=4, datatype=7, count=1),
            PointField(name='z', offset=8, datatype=7, count=1),
            PointField(name='intensity', offset=12, datatype=7, count=1),
            PointField(name='ring', offset=16, datatype=4, count=1),
            PointField(name='time', offset=18, datatype=7, count=1),
        ]
        rows = []
        stamp_ns = T0 * 10**9 + 120_000_000
        data = bytearray()
        n = 10
        for i in range(n):
            x = np.float32(5.0 * np.cos(0.3 * i))
            y = np.float32(5.0 * np.sin(0.3 * i))
            z = np.float32(-0.5 + 0.1 * i)
            if i == 4:
                z = np.float32('inf')
            dt = np.float32(0.015 * i)
            data += struct.pack('>ffffHf', x, y, z, 3.0 * i, i % 16, dt)
            if np.isfinite(z):
                t = stamp_ns * 1e-9 + float(dt)
                b = interp(samples, t)
                pose = compose(b, mount)
                wp = pose[0] + qrot(pose[1], np.array([x, y, z], dtype=float))
                rows.append((0, *wp, *pose[0], t))
        msg = PointCloud2(
            header=Header(stamp=stamp(stamp_ns), frame_id='velodyne'),
            height=1, width=n, fields=fields, is_bigendian=True,
            point_step=22, row_step=22 * n,
            data=np.frombuffer(bytes(data), dtype=np.uint8), is_dense=False,
        )
        w.write(c_pts, stamp_ns + 150_000_000,
                ts.serialize_cdr(msg, PointCloud2.__msgtype__, **be))
    (mcap,) = tmp.glob('*.mcap')
    shutil.copy(mcap, HERE / 'velodyne_be.mcap')
    shutil.rmtree(tmp.parent)
    write_expected(HERE / 'velodyne_expected.csv', rows)


def bad_cloud():
    tmp = Path(tempfile.mkdtemp()) / 'bag'
    with Writer(tmp, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        c_pts = w.add_connection('/points', PointCloud2.__msgtype__, typestore=ts)
        c_tf = w.add_connection('/tf', TFMessage.__msgtype__, typestore=ts)
        for k in range(2):
            ns = T0 * 10**9 + k * 100_000_000
            msg = TFMessage(transforms=[transform_msg(ns, 'odom', 'base_link',
                                                      np.zeros(3), np.array([0, 0, 0, 1.0]))])
            w.write(c_tf, ns, ts.serialize_cdr(msg, TFMessage.__msgtype__))
        fields = [PointField(name=n, offset=4 * i, datatype=7, count=1)
                  for i, n in enumerate('xyz')]
        msg = PointCloud2(
            header=Header(stamp=stamp(T0 * 10**9), frame_id='base_link'),
            height=2, width=3, fields=fields, is_bigendian=False, point_step=12,
            row_step=36, data=np.zeros(60, dtype=np.uint8), is_dense=True,
        )
        w.write(c_pts, T0 * 10**9 + 50_000_000, ts.serialize_cdr(msg, PointCloud2.__msgtype__))
    (mcap,) = tmp.glob('*.mcap')
    shutil.copy(mcap, HERE / 'bad_cloud.mcap')
    shutil.rmtree(tmp.parent)


def check_ours(paths):
    from rosbags.highlevel import AnyReader

    for p in paths:
        with AnyReader([Path(p)], default_typestore=ts) as r:
            counts = {}
            for conn, _, raw in r.messages():
                msg = r.deserialize(raw, conn.msgtype)
                counts[conn.topic] = counts.get(conn.topic, 0) + 1
                if conn.msgtype == 'sensor_msgs/msg/PointCloud2':
                    names = [f.name for f in msg.fields]
                    assert msg.row_step == msg.width * msg.point_step, p
                    assert len(msg.data) == msg.row_step * msg.height, p
                    assert names[:3] == ['x', 'y', 'z'], names
                elif conn.topic == '/tf_static':
                    t = msg.transforms[0]
                    assert (t.header.frame_id, t.child_frame_id) == ('base_link', 'lidar')
                elif conn.topic == '/tf':
                    t = msg.transforms[0]
                    assert (t.header.frame_id, t.child_frame_id) == ('odom', 'base_link')
                elif conn.msgtype == 'nav_msgs/msg/OccupancyGrid':
                    assert len(msg.data) == msg.info.width * msg.info.height
                    assert set(np.unique(msg.data)) <= set(range(-1, 101))
            for c in r.connections:
                if c.topic == '/tf_static':
                    assert c.ext.offered_qos_profiles[0].durability.name == 'TRANSIENT_LOCAL'
            print(p, 'read by rosbags:', counts)


if __name__ == '__main__':
    import sys

    if sys.argv[1:2] == ['--check-ours']:
        check_ours(sys.argv[2:])
    else:
        ouster()
        velodyne()
        bad_cloud()
