"""A Python client for stereoflowd: pyzmq sockets and the protobuf modules generated from
proto/stereoflow/v1/*.proto (``stereoflow.v1.*_pb2``, built by CMake into
``<build>/client/python``).

Control requests go over a REQ socket with a timeout; a REQ socket that timed out is closed and
recreated (ZeroMQ's "lazy pirate" pattern), so the client survives a daemon restart. Published
messages are read with :class:`Subscriber`, on the caller's thread.
"""

from __future__ import annotations

import math
import struct
from typing import Any, Dict, Iterable, Iterator, List, Optional, Sequence, Tuple

import zmq
import zmq.utils.z85

from stereoflow.v1 import common_pb2, control_pb2, depth_flow_pb2, flow_pb2, status_pb2

DEFAULT_PUB = "tcp://127.0.0.1:5555"
DEFAULT_CONTROL = "tcp://127.0.0.1:5556"
# Messages from the daemon larger than this are refused by ZeroMQ (ZMQ_MAXMSGSIZE) rather than
# allocated; the largest it sends is a snapshot (~1.5 MB at 640x480), as in the C++ client.
MAX_MESSAGE_BYTES = 64 << 20

TOPIC_FRAME = "flow"
TOPIC_SUMMARY = "flow.summary"
TOPIC_STATUS = "status"
TOPIC_DEPTH_FLOW = "depth_flow"
TOPIC_OBJECTS = "objects"
TOPIC_AVOIDANCE = "avoidance"

GRID_FIELDS = ("u", "v", "x", "y", "z", "vx", "vy", "vz", "du", "dv")

_APPLY = {
    "both": control_pb2.ROI_APPLY_BOTH,
    "image": control_pb2.ROI_APPLY_IMAGE,
    "points": control_pb2.ROI_APPLY_POINTS,
}
_FRAME = {"world": control_pb2.ROI_FRAME_WORLD, "container": control_pb2.ROI_FRAME_CONTAINER}


class StereoflowError(Exception):
    """A request failed. ``code`` is the daemon's Error.Code name (e.g. "OUT_OF_RANGE") or
    "TIMEOUT" / "BAD_REPLY" for client-side failures; ``field`` names the offending field."""

    def __init__(self, code: str, message: str, field: str = "") -> None:
        super().__init__(f"{code}: {message}" + (f" (field {field})" if field else ""))
        self.code = code
        self.message = message
        self.field = field

    @property
    def from_daemon(self) -> bool:
        return self.code not in ("TIMEOUT", "BAD_REPLY")


def decode_fields(cloud: Any, names: Sequence[str], what: str = "points") -> List[Tuple[float, ...]]:
    """The named fields of every point of a PointCloud as a list of tuples, read by the
    declared fields (FLOAT32 or FLOAT64 at any offset), not by assuming the daemon's layout."""
    if cloud.count == 0 or not cloud.data:
        return []  # a latest-value request without the blob leaves it empty
    layout = {}
    for f in cloud.fields:
        if f.name in names:
            if f.type == common_pb2.PackedField.FLOAT32:
                layout[f.name] = (f.offset, "<f", 4)
            elif f.type == common_pb2.PackedField.FLOAT64:
                layout[f.name] = (f.offset, "<d", 8)
            else:
                raise StereoflowError("BAD_REPLY", f"{what}: field {f.name} is not a float")
    if set(layout) != set(names):
        raise StereoflowError("BAD_REPLY", f"{what}: fields {', '.join(names)} are required")
    stride = cloud.point_stride
    if stride == 0 or len(cloud.data) != cloud.count * stride:
        raise StereoflowError(
            "BAD_REPLY", f"{what}: {len(cloud.data)} bytes for {cloud.count} x {stride}")
    data = cloud.data
    out = []
    for i in range(cloud.count):
        base = i * stride
        out.append(tuple(struct.unpack_from(layout[k][1], data, base + layout[k][0])[0]
                         for k in names))
    return out


def decode_points(cloud: Any) -> List[Tuple[float, ...]]:
    """The points of a PointCloud as a list of (x, y, z) tuples."""
    return decode_fields(cloud, ("x", "y", "z"))


def decode_grid(depth_flow: Any) -> List[Dict[str, float]]:
    """The grid of a DepthFlowFrame as dicts with u, v (px), x, y, z (m), vx, vy, vz (m/s,
    relative velocity) and du, dv (px, image motion), rectified left camera frame."""
    return [dict(zip(GRID_FIELDS, t)) for t in decode_fields(depth_flow.grid, GRID_FIELDS, "grid")]


def _vec3(msg, v):
    x, y, z = (float(c) for c in v)
    msg.x, msg.y, msg.z = x, y, z


def cone(apex: Sequence[float], axis: Sequence[float], half_angle_deg: float, length_m: float,
         apply: Optional[str] = None, frame: str = "world") -> Any:
    """An ROI cone as a dict for :meth:`Client.set_roi` (metres; frame "world" or "container":
    then it follows the source container's poses, :meth:`Client.set_container_pose`)."""
    d = {"apex": apex, "axis": axis, "half_angle_deg": half_angle_deg, "length_m": length_m, "frame": frame}
    if apply is not None:
        d["apply"] = apply
    return d


def box(min_corner: Sequence[float], max_corner: Sequence[float], apply: Optional[str] = None,
        frame: str = "world") -> Any:
    """An ROI box as a dict for :meth:`Client.set_roi` (axis-aligned in its frame)."""
    d = {"min": min_corner, "max": max_corner, "frame": frame}
    if apply is not None:
        d["apply"] = apply
    return d


def _flat_pose(T):
    rows = list(T)
    return [float(v) for row in rows for v in row] if len(rows) == 4 else [float(v) for v in rows]


def read_key_file(path: str) -> str:
    """The Z85 CURVE key of a key file as ``stereoflowctl keygen`` writes it: its first line
    that is neither empty nor a '#' comment (docs/service.md). Raises ValueError otherwise."""
    try:
        f = open(path)
    except OSError as e:
        raise ValueError(f"{path}: cannot read the key file: {e.strerror}") from e
    with f:
        for line in f:
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            if len(line) != 40:
                break
            try:
                zmq.utils.z85.decode(line)
            except Exception:  # not Z85
                break
            return line
    raise ValueError(f"{path}: expected a 40-character Z85 CURVE key (stereoflowctl keygen writes them)")


class CurveKeys:
    """CURVE for a daemon with api.security: the daemon's public key file (SERVER.pub) and this
    client's secret key file (CLIENT.secret, whose CLIENT.pub the daemon authorises)."""

    def __init__(self, server_public_key_file: str, client_secret_key_file: str) -> None:
        if not zmq.has("curve"):
            raise ValueError("this libzmq is built without CURVE (libsodium)")
        self.server_public = read_key_file(server_public_key_file).encode()
        self.client_secret = read_key_file(client_secret_key_file).encode()
        self.client_public = zmq.curve_public(self.client_secret)

    def apply(self, sock: zmq.Socket) -> None:
        """Makes ``sock`` a CURVE client (before connect)."""
        sock.curve_serverkey = self.server_public
        sock.curve_publickey = self.client_public
        sock.curve_secretkey = self.client_secret


class Client:
    """Control requests to one stereoflowd. Every method raises :class:`StereoflowError` on
    failure (a daemon error, or "TIMEOUT" after ``timeout_s`` per attempt). With
    ``server_public_key_file`` and ``client_secret_key_file`` both sockets use CURVE; a daemon
    that does not authorise the key answers nothing (TIMEOUT)."""

    def __init__(self, pub_endpoint: str = DEFAULT_PUB, control_endpoint: str = DEFAULT_CONTROL,
                 timeout_s: float = 1.0, read_retries: int = 1,
                 context: Optional[zmq.Context] = None,
                 server_public_key_file: Optional[str] = None,
                 client_secret_key_file: Optional[str] = None) -> None:
        self.pub_endpoint = pub_endpoint
        self.control_endpoint = control_endpoint
        self.timeout_s = timeout_s
        self.read_retries = read_retries
        self._ctx = context or zmq.Context.instance()
        self._req = None
        self._next_id = 0
        self._keys = None
        if server_public_key_file or client_secret_key_file:
            if not (server_public_key_file and client_secret_key_file):
                raise ValueError("CURVE needs both server_public_key_file and client_secret_key_file")
            self._keys = CurveKeys(server_public_key_file, client_secret_key_file)

    def close(self) -> None:
        if self._req is not None:
            self._req.close(linger=0)
            self._req = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- transport ------------------------------------------------------------------------

    def _call(self, kind, expected, read_only, fill=None, extra_wait_s=0.0):
        self._next_id += 1
        req = control_pb2.Request(request_id=self._next_id)
        sub = getattr(req, kind)
        sub.SetInParent()
        if fill is not None:
            fill(sub)
        payload = req.SerializeToString()
        attempts = 1 + (max(0, self.read_retries) if read_only else 0)
        timeout_ms = int((self.timeout_s + extra_wait_s) * 1000)
        for _ in range(attempts):
            if self._req is None:
                self._req = self._ctx.socket(zmq.REQ)
                self._req.setsockopt(zmq.LINGER, 0)
                self._req.setsockopt(zmq.MAXMSGSIZE, MAX_MESSAGE_BYTES)
                if self._keys is not None:
                    self._keys.apply(self._req)
                self._req.connect(self.control_endpoint)
            self._req.send(payload)
            if not self._req.poll(timeout_ms, zmq.POLLIN):
                self.close()  # lazy pirate: a REQ socket without its reply cannot send again
                continue
            reply = control_pb2.Reply()
            try:
                reply.ParseFromString(self._req.recv())
            except Exception as e:  # protobuf's DecodeError
                raise StereoflowError("BAD_REPLY", f"not a stereoflow.v1.Reply: {e}") from e
            if reply.HasField("error"):
                e = reply.error
                raise StereoflowError(control_pb2.Error.Code.Name(e.code), e.message, e.field)
            if reply.WhichOneof("result") != expected:
                raise StereoflowError("BAD_REPLY", f"reply {reply.WhichOneof('result')!r}, "
                                                   f"expected {expected!r}")
            return getattr(reply, expected)
        raise StereoflowError(
            "TIMEOUT", f"no reply from {self.control_endpoint} within {timeout_ms} ms "
                       f"({attempts} attempt{'s' if attempts > 1 else ''})")

    # -- requests -------------------------------------------------------------------------

    def status(self) -> Any:
        """GetStatus -> stereoflow.v1.Status."""
        return self._call("get_status", "status", True)

    def latest(self, include_points: bool = True) -> Any:
        """GetLatestFlow -> stereoflow.v1.FlowFrame, or None before the first update."""
        def fill(m):
            m.include_points = include_points
        r = self._call("get_latest_flow", "latest_flow", True, fill)
        return r.frame if r.available else None

    def set_roi(self, cones: Iterable[Any] = (), boxes: Iterable[Any] = (),
                exclusions: Iterable[Any] = (), apply: str = "both") -> int:
        """SetRoi with cones/boxes as dicts (see :func:`cone`, :func:`box`) -> ROI version."""
        def fill(m):
            for c in cones:
                pc = m.cones.add()
                _vec3(pc.apex, c["apex"])
                _vec3(pc.axis, c["axis"])
                pc.half_angle_deg = float(c["half_angle_deg"])
                pc.length_m = float(c["length_m"])
                if "apply" in c:
                    pc.apply = _APPLY[c["apply"]]
                pc.frame = _FRAME[c.get("frame", "world")]
            for dst, src in ((m.boxes, boxes), (m.exclusions, exclusions)):
                for b in src:
                    pb = dst.add()
                    _vec3(pb.min, b["min"])
                    _vec3(pb.max, b["max"])
                    if "apply" in b:
                        pb.apply = _APPLY[b["apply"]]
                    pb.frame = _FRAME[b.get("frame", "world")]
            m.apply = _APPLY[apply]
        return self._call("set_roi", "set_roi", False, fill).roi_version

    def clear_roi(self) -> int:
        """ClearRoi (back to the daemon config's static ROI) -> the new ROI version."""
        return self._call("clear_roi", "clear_roi", False).roi_version

    def set_camera_pose(self, T_world_camera: Sequence[Any], t_ns: int = 0) -> int:
        """SetCameraPose with 16 row-major numbers (or a 4x4 nested list) -> poses held."""
        def fill(m):
            m.t_ns = int(t_ns)
            m.t_world_camera.extend(_flat_pose(T_world_camera))
        return self._call("set_camera_pose", "set_camera_pose", False, fill).poses_held

    def set_source_container(self, spout: Sequence[float], box: Optional[Tuple[Any, Any]] = None,
                             cylinder: Optional[Tuple[float, float, float]] = None,
                             prism: Optional[Tuple[Any, float, float]] = None,
                             margin_px: Optional[float] = None, margin_m: Optional[float] = None,
                             keep_radius_m: Optional[float] = None,
                             keep_length_m: Optional[float] = None,
                             exit_velocity: Optional[Sequence[float]] = None) -> int:
        """SetSourceContainer (container frame, metres) -> container version. Exactly one shape:
        box=(min_xyz, max_xyz), cylinder=(radius_m, z_min_m, z_max_m) about the container's z,
        prism=([(x, y), ...], z_min_m, z_max_m) convex. exit_velocity=(x, y, z) m/s in the
        container frame. Margins and keep tube unset: the daemon's defaults."""
        def fill(m):
            if box is not None:
                _vec3(m.box.min, box[0])
                _vec3(m.box.max, box[1])
            if cylinder is not None:
                m.cylinder.radius_m, m.cylinder.z_min_m, m.cylinder.z_max_m = (float(v) for v in cylinder)
            if prism is not None:
                m.prism.polygon.extend(float(c) for v in prism[0] for c in v)
                m.prism.z_min_m, m.prism.z_max_m = float(prism[1]), float(prism[2])
            _vec3(m.spout, spout)
            if exit_velocity is not None:
                _vec3(m.exit_velocity, exit_velocity)
            for name, v in (("margin_px", margin_px), ("margin_m", margin_m), ("keep_radius_m", keep_radius_m),
                            ("keep_length_m", keep_length_m)):
                if v is not None:
                    setattr(m, name, float(v))
        return self._call("set_source_container", "set_source_container", False, fill).container_version

    def clear_source_container(self) -> int:
        """ClearSourceContainer -> container version."""
        return self._call("clear_source_container", "clear_source_container", False).container_version

    def set_container_pose(self, T_world_container: Sequence[Any], t_ns: int = 0) -> int:
        """SetContainerPose with 16 row-major numbers (or a 4x4 nested list) -> container poses held."""
        def fill(m):
            m.t_ns = int(t_ns)
            m.t_world_container.extend(_flat_pose(T_world_container))
        return self._call("set_container_pose", "set_container_pose", False, fill).poses_held

    def get_config(self) -> Any:
        """GetConfig -> stereoflow.v1.ConfigReply (yaml, params, params_version)."""
        return self._call("get_config", "config", True)

    def set_params(self, params: Dict[str, Any]) -> Any:
        """SetParams from a {name: value} dict, all or nothing -> stereoflow.v1.ParamsReply."""
        def fill(m):
            for k, v in params.items():
                m.params.add(name=k, value=float(v))
        return self._call("set_params", "set_params", False, fill)

    def pause(self) -> bool:
        return self._call("pause", "pause", False).paused

    def resume(self) -> bool:
        return self._call("resume", "resume", False).paused

    def start_recording(self, dir: str = "", image_format: str = "png", max_seconds: float = 0.0,
                        max_bytes: int = 0) -> Any:
        """StartRecording; the recording stops by itself after ``max_seconds`` or ``max_bytes``
        (0: the daemon's service.recording_max_* limits, which a request may only tighten)."""
        def fill(m):
            m.dir = dir
            m.image_format = image_format
            m.max_seconds = max_seconds
            m.max_bytes = max_bytes
        # Answered once the daemon has allocated the recording's buffers and written its first
        # files (can exceed the request timeout on a loaded machine; at most 10 s more).
        return self._call("start_recording", "start_recording", False, fill, extra_wait_s=10.0)

    def stop_recording(self) -> Any:
        # Answered once the daemon's writer has written what is queued (at most 60 s).
        return self._call("stop_recording", "stop_recording", False, extra_wait_s=60.0)

    def snapshot(self) -> Any:
        """GetSnapshot (waits for the next processed pair) -> stereoflow.v1.SnapshotReply."""
        return self._call("get_snapshot", "snapshot", True, extra_wait_s=1.5)

    def latest_depth_flow(self, include_grid: bool = False) -> Optional[Any]:
        """GetLatestDepthFlow -> stereoflow.v1.LatestDepthFlow (depth_flow, objects, avoidance),
        or None before the first depth-flow update (or without that pipeline)."""
        def fill(m):
            m.include_grid = include_grid
        r = self._call("get_latest_depth_flow", "latest_depth_flow", True, fill)
        return r if r.available else None

    def send_odometry(self, samples: Sequence[Tuple[Any, ...]]) -> Any:
        """StreamOdometry. ``samples``: (t_ns, pose) with 16 row-major numbers, or
        (t_ns, (vx, vy, vz), (wx, wy, wz)) for a base-frame twist; t_ns 0 = now, increasing.
        -> stereoflow.v1.OdometryReply (accepted, samples_total, last_t_ns)."""
        def fill(m):
            for s in samples:
                o = m.samples.add()
                o.t_ns = int(s[0])
                if len(s) == 2:
                    o.pose.m.extend(float(v) for v in s[1])
                else:
                    _vec3(o.twist.linear_mps, s[1])
                    _vec3(o.twist.angular_radps, s[2])
        return self._call("stream_odometry", "stream_odometry", False, fill)

    def subscribe(self, topics: Sequence[str] = (TOPIC_SUMMARY,)) -> "Subscriber":
        """A :class:`Subscriber` to this daemon's PUB endpoint."""
        return Subscriber(self.pub_endpoint, topics, self._ctx, self._keys)


class Subscriber:
    """Reads published messages: ``recv(timeout_s)`` returns ``(topic, message)`` or None.
    Topics are matched exactly ("flow" does not deliver "flow.summary"). Iterating yields
    messages until ``close()``."""

    _TYPES = {
        TOPIC_FRAME: flow_pb2.FlowFrame,
        TOPIC_SUMMARY: flow_pb2.FlowSummaryMsg,
        TOPIC_STATUS: status_pb2.Status,
        TOPIC_DEPTH_FLOW: depth_flow_pb2.DepthFlowFrame,
        TOPIC_OBJECTS: depth_flow_pb2.ObjectsFrame,
        TOPIC_AVOIDANCE: depth_flow_pb2.AvoidanceMsg,
    }

    def __init__(self, endpoint: str, topics: Sequence[str] = (TOPIC_SUMMARY,),
                 context: Optional[zmq.Context] = None, keys: Optional[CurveKeys] = None) -> None:
        for t in topics:
            if t not in self._TYPES:
                raise ValueError(f"unknown topic {t!r}; known: {sorted(self._TYPES)}")
        self.topics = set(topics)
        self._sock = (context or zmq.Context.instance()).socket(zmq.SUB)
        self._sock.setsockopt(zmq.LINGER, 0)
        self._sock.setsockopt(zmq.MAXMSGSIZE, MAX_MESSAGE_BYTES)
        for t in self.topics:
            self._sock.setsockopt_string(zmq.SUBSCRIBE, t)
        if keys is not None:
            keys.apply(self._sock)
        self._sock.connect(endpoint)
        self.last_sequence = {}
        self.gaps = 0

    def recv(self, timeout_s: Optional[float] = 1.0) -> Optional[Tuple[str, Any]]:
        """The next message of a subscribed topic, or None after ``timeout_s``."""
        deadline_ms = None if timeout_s is None else max(0, int(timeout_s * 1000))
        while True:
            if not self._sock.poll(deadline_ms, zmq.POLLIN):
                return None
            parts = self._sock.recv_multipart()
            if len(parts) != 2:
                continue
            topic = parts[0].decode("utf-8", "replace")
            if topic not in self.topics:
                continue  # a longer topic that shares the prefix
            msg = self._TYPES[topic]()
            msg.ParseFromString(parts[1])
            seq = msg.sequence if topic == TOPIC_STATUS else msg.header.sequence
            last = self.last_sequence.get(topic)
            if last is not None and seq > last + 1:
                self.gaps += seq - last - 1
            self.last_sequence[topic] = seq
            return topic, msg

    def __iter__(self) -> Iterator[Tuple[str, Any]]:
        while self._sock is not None:
            m = self.recv(None)
            if m is not None:
                yield m

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close(linger=0)
            self._sock = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def average_relative(summary: Any, target: Sequence[float]) -> Optional[Tuple[float, float, float]]:
    """(dx, dy, dz) of a FlowSummary's average from ``target``, or None without flow."""
    if not summary.flow or summary.n_points_avg == 0:
        return None
    a = summary.avg
    d = (a.x - target[0], a.y - target[1], a.z - target[2])
    return d if all(math.isfinite(v) for v in d) else None
