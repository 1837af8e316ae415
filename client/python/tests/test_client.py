#!/usr/bin/env python3
"""The Python client against the real stereoflowd (synthetic scene, ipc:// sockets in a
temporary directory). Run by ctest as `client_python`:

    PYTHONPATH=<src>/client/python:<build>/client/python python3 test_client.py --daemon PATH
"""

import argparse
import csv
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
import unittest

import zmq

from stereoflow_client import (Client, StereoflowError, Subscriber, box, cone, decode_grid,
                               decode_points)

DAEMON = None
# Waits (daemon start, how long to record) scale for the sanitizer passes, as in the C++
# harnesses (tests/wait_scale.hpp); 1 in the default run.
WAIT_SCALE = int(os.environ.get("STEREOFLOW_TEST_WAIT_SCALE", "1"))
SLOW_MOTION = int(os.environ.get("STEREOFLOW_TEST_SLOW_MOTION", str(WAIT_SCALE)))
EXAMPLE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "examples",
                       "record_summaries.py")


class Daemon:
    def __init__(self, api_extra=""):
        self.dir = tempfile.TemporaryDirectory(prefix="sfpy-", dir="/tmp")
        d = self.dir.name
        self.pub = f"ipc://{d}/pub.sock"
        self.control = f"ipc://{d}/control.sock"
        os.makedirs(f"{d}/recordings")
        self.config = f"{d}/stereoflowd.yaml"
        with open(self.config, "w") as f:
            f.write(f"api:\n  pub_endpoint: {self.pub}\n  control_endpoint: {self.control}\n{api_extra}"
                    f"service:\n  status_period_s: 0.25\n  recordings_dir: {d}/recordings\n")
            if SLOW_MOTION > 1:  # the scene in slow motion, as tests/wait_scale.hpp slow_cameras_yaml()
                f.write(f"cameras:\n  left: {{slow_motion: {SLOW_MOTION}}}\n  right: {{slow_motion: {SLOW_MOTION}}}\n")
        self.log = open(f"{d}/stereoflowd.log", "w")
        self.proc = subprocess.Popen([DAEMON, "--config", self.config, "--log-level", "notice"],
                                     stdout=self.log, stderr=subprocess.STDOUT)

    def wait_ready(self, timeout_s=30, **keys):
        c = Client(self.pub, self.control, timeout_s=0.5, read_retries=0, **keys)
        end = time.monotonic() + timeout_s * WAIT_SCALE
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                break
            try:
                if c.latest(include_points=False) is not None:
                    return True
            except StereoflowError:
                pass
            time.sleep(0.1)
        with open(self.log.name) as f:
            raise RuntimeError("stereoflowd did not come up:\n" + f.read())

    def stop(self):
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=5 * WAIT_SCALE)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.log.close()
        self.dir.cleanup()


class PythonClientTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.daemon = Daemon()
        cls.daemon.wait_ready()

    @classmethod
    def tearDownClass(cls):
        cls.daemon.stop()

    def client(self, **kw):
        return Client(self.daemon.pub, self.daemon.control, timeout_s=3.0, **kw)

    def tearDown(self):
        with self.client() as c:
            c.clear_roi()

    def test_latest_answers_at_once_with_decoded_points(self):
        with self.client() as c:
            f = c.latest()
        self.assertIsNotNone(f)
        self.assertGreater(f.header.sequence, 0)
        self.assertEqual(f.header.frame_id, "world")
        pts = decode_points(f.points)
        self.assertEqual(len(pts), f.summary.n_points)
        self.assertTrue(all(math.isfinite(v) for p in pts for v in p))

    def test_subscribe_summaries_in_order_and_topics_match_exactly(self):
        with self.client() as c, c.subscribe(["flow.summary", "status"]) as sub:
            seqs, statuses = [], 0
            end = time.monotonic() + 15 * WAIT_SCALE
            while time.monotonic() < end and (len(seqs) < 20 or statuses < 2):
                m = sub.recv(timeout_s=1.0)
                if m is None:
                    continue
                topic, msg = m
                if topic == "flow.summary":
                    seqs.append(msg.header.sequence)
                else:
                    self.assertEqual(topic, "status")
                    statuses += 1
        self.assertGreaterEqual(len(seqs), 20)
        self.assertGreaterEqual(statuses, 2)
        self.assertEqual(seqs, sorted(seqs))
        # "flow" is a prefix of "flow.summary": a frame subscriber sees frames only.
        with Subscriber(self.daemon.pub, ["flow"]) as sub:
            for _ in range(5):
                m = sub.recv(timeout_s=5.0 * WAIT_SCALE)  # the next frame: see WAIT_SCALE
                self.assertIsNotNone(m)
                self.assertEqual(m[0], "flow")
                self.assertEqual(len(decode_points(m[1].points)), m[1].summary.n_points)

    def test_summaries_carry_the_stream_model(self):
        fits = {"no_points", "too_short", "not_ballistic", "ballistic", "vertical"}
        seen = []
        with self.client() as c, c.subscribe(["flow.summary"]) as sub:
            end = time.monotonic() + 15 * WAIT_SCALE
            while time.monotonic() < end and len(seen) < 60:
                m = sub.recv(timeout_s=1.0)
                if m is not None:
                    seen.append(m[1].summary.flow_dynamics)
        self.assertGreaterEqual(len(seen), 60)
        for d in seen:
            self.assertIn(d.fit, fits)
            self.assertIn(d.speed_source, {"none", "ballistic", "texture"})
        # Without a planner's ROI the container's flow points come too: a fit or not, the
        # model has points and says what it found.
        self.assertTrue(any(d.n_points > 0 for d in seen))
        for d in (d for d in seen if d.fit == "ballistic"):
            self.assertGreater(d.horizontal_speed_mps, 0)
            self.assertGreater(d.exit_speed_mps, 0)
            self.assertAlmostEqual(math.hypot(d.direction.x, d.direction.y), 1.0, places=6)

    def test_set_roi_version_is_echoed_and_errors_name_the_field(self):
        with self.client() as c:
            v = c.set_roi(cones=[cone((0, 0, 0.09), (0, 0, 1), 30, 0.25, apply="points")],
                          exclusions=[box((0.3, -0.05, 0), (0.4, 0.05, 0.3))])
            self.assertGreater(v, 0)
            end = time.monotonic() + 10
            seen = False
            while time.monotonic() < end and not seen:
                f = c.latest(include_points=False)
                seen = f is not None and f.header.roi_version == v
                time.sleep(0.05)
            self.assertTrue(seen, f"roi_version {v} never appeared")
            with self.assertRaises(StereoflowError) as e:
                c.set_roi(cones=[cone((0, 0, 0.09), (0, 0, 1), 95, 0.25)])
            self.assertEqual(e.exception.code, "OUT_OF_RANGE")
            self.assertIn("half_angle_deg", e.exception.field)
            self.assertTrue(e.exception.from_daemon)
            with self.assertRaises(StereoflowError) as e:
                c.set_params({"no.such.param": 1})
            self.assertEqual(e.exception.code, "NOT_FOUND")

    def test_status_config_pose(self):
        with self.client() as c:
            st = c.status()
            self.assertEqual(len(st.cameras), 2)
            self.assertGreater(st.heap_in_use_kb, 0)
            self.assertGreaterEqual(st.heap_held_kb, st.heap_in_use_kb)
            cfg = c.get_config()
            self.assertIn("service.status_period_s", [p.name for p in cfg.params])
            self.assertGreaterEqual(c.set_camera_pose([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0],
                                                       [0, 0, 0, 1]]), 1)

    def test_source_container_set_pose_clear_and_errors(self):
        with self.client() as c:
            v = c.set_source_container((0.04, 0, 0.06), box=((-0.04, -0.03, -0.06), (0.04, 0.03, 0.06)),
                                       margin_px=2)
            self.assertGreater(v, 0)
            v2 = c.set_source_container((0.035, 0, 0.07), cylinder=(0.035, -0.05, 0.07))
            self.assertEqual(v2, v + 1)
            v3 = c.set_source_container((0, 0, 0.1), prism=([(0, 0), (0.05, 0), (0, 0.05)], 0, 0.1))
            self.assertEqual(v3, v + 2)
            self.assertEqual(c.set_container_pose([[1, 0, 0, 0.1], [0, 1, 0, 0], [0, 0, 1, 0.2], [0, 0, 0, 1]]), 1)
            self.assertGreater(c.set_roi(cones=[cone((0.04, 0, 0.06), (0, 0, -1), 20, 0.3, frame="container")]), 0)
            with self.assertRaises(StereoflowError) as e:
                c.set_source_container((0, 0, 0), prism=([(0, 0), (0.1, 0), (0.02, 0.01), (0, 0.1)], 0, 0.1))
            self.assertEqual(e.exception.code, "OUT_OF_RANGE")
            self.assertEqual(e.exception.field, "set_source_container.prism.polygon")
            with self.assertRaises(StereoflowError) as e:
                c.set_source_container((0, 0, 0), cylinder=(float("nan"), 0, 0.1))
            self.assertEqual(e.exception.code, "INVALID_ARGUMENT")
            self.assertEqual(e.exception.field, "set_source_container.cylinder.radius_m")
            self.assertEqual(c.clear_source_container(), v + 3)
            c.clear_roi()

    def test_example_records_summaries_to_csv(self):
        out = os.path.join(self.daemon.dir.name, "summaries.csv")
        # 2 s of the scene: in slow motion (the sanitizer passes) the scene's 120 frames take
        # SLOW_MOTION times longer (scaling by WAIT_SCALE alone left an instrumented daemon on a
        # loaded machine 5 rows in 20 s under TSan).
        seconds = 2 * max(WAIT_SCALE, SLOW_MOTION)
        r = subprocess.run([sys.executable, EXAMPLE, out, "--seconds", str(seconds), "--pub", self.daemon.pub,
                            "--control", self.daemon.control,
                            "--roi-cone", "0,0,0.09,0,0,1,30,0.25"],
                           capture_output=True, text=True, timeout=60 + 2 * seconds)
        self.assertEqual(r.returncode, 0, r.stdout + r.stderr)
        with open(out) as f:
            rows = list(csv.DictReader(f))
        self.assertGreater(len(rows), 10)
        seqs = [int(r["sequence"]) for r in rows]
        self.assertEqual(seqs, sorted(seqs))
        for r in rows:
            self.assertIn(r["flow"], ("0", "1"))
            if r["flow"] == "1" and r["avg_x"]:
                self.assertTrue(math.isfinite(float(r["avg_x"])))


def write_key_pair(base):
    """BASE.pub and BASE.secret as stereoflowctl keygen writes them."""
    public, secret = zmq.curve_keypair()
    with open(base + ".pub", "w") as f:
        f.write("# stereoflow CURVE public key\n" + public.decode() + "\n")
    with open(base + ".secret", "w") as f:
        f.write("# stereoflow CURVE secret key\n" + secret.decode() + "\n")


class SecureDaemonTest(unittest.TestCase):
    """A daemon with api.security: the authorised key is answered and receives, another key
    gets nothing (TIMEOUT, no message) and changes nothing."""

    @classmethod
    def setUpClass(cls):
        cls.keys = tempfile.TemporaryDirectory(prefix="sfpykeys-", dir="/tmp")
        k = cls.keys.name
        os.makedirs(f"{k}/clients")
        for name in ("server", "planner", "stranger"):
            write_key_pair(f"{k}/{name}")
        os.rename(f"{k}/planner.pub", f"{k}/clients/planner.pub")
        cls.daemon = Daemon(f"  security:\n    server_secret_key_file: {k}/server.secret\n"
                            f"    authorized_keys_dir: {k}/clients\n")
        cls.daemon.wait_ready(server_public_key_file=f"{k}/server.pub",
                              client_secret_key_file=f"{k}/planner.secret")

    @classmethod
    def tearDownClass(cls):
        cls.daemon.stop()
        cls.keys.cleanup()

    def client(self, who, timeout_s=3.0):
        k = self.keys.name
        return Client(self.daemon.pub, self.daemon.control, timeout_s=timeout_s, read_retries=0,
                      server_public_key_file=f"{k}/server.pub", client_secret_key_file=f"{k}/{who}.secret")

    def test_authorised_key_is_answered_and_receives(self):
        with self.client("planner") as c:
            self.assertGreaterEqual(c.status().pairs_per_s, 0)
            with c.subscribe(["status"]) as sub:
                self.assertIsNotNone(sub.recv(timeout_s=5.0 * WAIT_SCALE))

    def test_another_key_gets_nothing_and_changes_nothing(self):
        with self.client("planner") as owner:
            before = owner.status().roi_version
            with self.client("stranger", timeout_s=0.5) as c, c.subscribe(["status"]) as stranger_sub:
                with self.assertRaises(StereoflowError) as e:
                    c.set_roi(cones=[cone((5, 5, 5), (0, 0, 1), 10, 0.1)])
                self.assertEqual(e.exception.code, "TIMEOUT")
                # The owner, subscribed after the stranger, receives two status messages; the
                # stranger none.
                with owner.subscribe(["status"]) as sub:
                    for _ in range(2):
                        self.assertIsNotNone(sub.recv(timeout_s=5.0 * WAIT_SCALE))
                self.assertIsNone(stranger_sub.recv(timeout_s=0))
            self.assertEqual(owner.status().roi_version, before)

    def test_unreadable_key_file_is_a_value_error(self):
        with self.assertRaises(ValueError):
            Client(self.daemon.pub, self.daemon.control, server_public_key_file="/nonexistent.pub",
                   client_secret_key_file=f"{self.keys.name}/planner.secret")


class NoDaemonTest(unittest.TestCase):
    def test_timeout_instead_of_hang(self):
        with tempfile.TemporaryDirectory(prefix="sfpy-", dir="/tmp") as d:
            c = Client(f"ipc://{d}/p.sock", f"ipc://{d}/c.sock", timeout_s=0.2, read_retries=1)
            t0 = time.monotonic()
            with self.assertRaises(StereoflowError) as e:
                c.status()
            self.assertEqual(e.exception.code, "TIMEOUT")
            self.assertLess(time.monotonic() - t0, 3.0)
            with self.assertRaises(StereoflowError):
                c.clear_roi()
            c.close()


class DecodeGridTest(unittest.TestCase):
    def test_grid_is_read_by_its_declared_fields(self):
        import struct
        from stereoflow.v1 import common_pb2, depth_flow_pb2
        f = depth_flow_pb2.DepthFlowFrame()
        names = ("u", "v", "x", "y", "z", "vx", "vy", "vz", "du", "dv")
        # Reversed order and a padding float: readers must follow `fields`, not assume a layout.
        for i, n in enumerate(reversed(names)):
            f.grid.fields.add(name=n, offset=4 * i, type=common_pb2.PackedField.FLOAT32)
        f.grid.point_stride = 44
        values = {n: float(k) for k, n in enumerate(names)}
        f.grid.data = struct.pack("<11f", *[values[n] for n in reversed(names)], 99.0)
        f.grid.count = 1
        g = decode_grid(f)
        self.assertEqual(len(g), 1)
        self.assertEqual(g[0]["u"], 0.0)
        self.assertEqual(g[0]["z"], 4.0)
        self.assertEqual(g[0]["dv"], 9.0)
        f.grid.count = 2  # the blob no longer matches its description
        with self.assertRaises(StereoflowError):
            decode_grid(f)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--daemon", required=True, help="path of the stereoflowd executable")
    args, rest = ap.parse_known_args()
    DAEMON = args.daemon
    unittest.main(argv=[sys.argv[0]] + rest, verbosity=2)
