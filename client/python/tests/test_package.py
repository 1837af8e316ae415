#!/usr/bin/env python3
"""The Python client as a package: built and installed offline into a fresh venv (Debian's
setuptools, no download, `--no-build-isolation --no-index`), then used from that venv only
(no PYTHONPATH) against the real stereoflowd. Run by ctest as `client_python_package`:

    PYTHONPATH=<src>/client/python:<build>/client/python python3 test_package.py \
        --daemon PATH --proto-dir <src>/proto

Asserted: the installed modules come from the venv (the generated protobuf modules included),
the points arrive as a zero-copy numpy structured array equal to the tuple decoder's,
`python -m stereoflow_client watch/status` work and fail as documented, and the record and
plot examples produce a CSV and a PNG.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import unittest

import test_client
from test_client import WAIT_SCALE, Daemon

SRC = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
PROTO_DIR = None


def clean_env():
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


class PackageTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.TemporaryDirectory(prefix="sfpkg-", dir="/tmp")
        # Build from a copy, so that the build leaves nothing in the source tree.
        src = os.path.join(cls.tmp.name, "src")
        shutil.copytree(SRC, src, ignore=shutil.ignore_patterns(
            "build", "*.egg-info", "__pycache__", "tests"))
        venv = os.path.join(cls.tmp.name, "venv")
        subprocess.run(["/usr/bin/python3", "-m", "venv", "--system-site-packages", venv],
                       check=True)
        cls.python = os.path.join(venv, "bin", "python")
        env = clean_env()
        env["STEREOFLOW_PROTO_DIR"] = PROTO_DIR
        r = subprocess.run([cls.python, "-m", "pip", "install", "--no-build-isolation",
                            "--no-index", "--disable-pip-version-check", src],
                           env=env, capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"pip install failed:\n{r.stdout}\n{r.stderr}")
        cls.venv = venv
        cls.daemon = Daemon()
        cls.daemon.wait_ready()

    @classmethod
    def tearDownClass(cls):
        cls.daemon.stop()
        cls.tmp.cleanup()

    def run_py(self, *args, timeout=60):
        return subprocess.run([self.python, *args], env=clean_env(), capture_output=True,
                              text=True, timeout=timeout * WAIT_SCALE, cwd=self.tmp.name)

    def test_installed_modules_come_from_the_venv(self):
        r = self.run_py("-c", "import stereoflow_client, stereoflow.v1.flow_pb2 as f;"
                              "print(stereoflow_client.__file__); print(f.__file__)")
        self.assertEqual(r.returncode, 0, r.stderr)
        for path in r.stdout.split():
            self.assertTrue(path.startswith(self.venv), path)

    def test_points_are_a_zero_copy_structured_array_equal_to_the_tuples(self):
        code = (
            "import numpy as np\n"
            "from stereoflow_client import Client, points_array, xyz, decode_points\n"
            f"c = Client({self.daemon.pub!r}, {self.daemon.control!r}, timeout_s=3.0)\n"
            "for _ in range(200):\n"
            "    f = c.latest()\n"
            "    if f is not None and f.points.count > 0: break\n"
            "a = points_array(f.points)\n"
            "t = np.array(decode_points(f.points))\n"
            "assert a.dtype.names[:3] == ('x', 'y', 'z'), a.dtype\n"
            "assert len(a) == f.points.count == len(t) > 0\n"
            "assert not a.flags.owndata and not a.flags.writeable\n"
            "assert np.array_equal(xyz(f.points), t)\n"
            "print(len(a))\n")
        r = self.run_py("-c", code)
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertGreater(int(r.stdout.strip()), 0)

    def test_points_array_follows_the_declared_fields_not_a_fixed_layout(self):
        code = (
            "import struct\n"
            "from stereoflow.v1 import common_pb2\n"
            "from stereoflow_client import points_array\n"
            "c = common_pb2.PointCloud(point_stride=24, count=2)\n"
            "F = common_pb2.PackedField\n"
            "c.fields.add(name='z', offset=0, type=F.FLOAT32)\n"
            "c.fields.add(name='x', offset=4, type=F.FLOAT64)\n"
            "c.fields.add(name='id', offset=12, type=F.UINT16)\n"
            "c.data = struct.pack('<fdH10x', 1.5, 2.25, 7) + struct.pack('<fdH10x', -3.0, 4.0, 9)\n"
            "a = points_array(c)\n"
            "assert list(a['z']) == [1.5, -3.0] and list(a['x']) == [2.25, 4.0], a\n"
            "assert list(a['id']) == [7, 9]\n"
            "c.count = 3\n"
            "try:\n"
            "    points_array(c)\n"
            "    raise SystemExit('a blob that does not match count x stride was accepted')\n"
            "except ValueError:\n"
            "    pass\n"
            "assert len(points_array(common_pb2.PointCloud())) == 0\n")
        r = self.run_py("-c", code)
        self.assertEqual(r.returncode, 0, r.stderr)

    def test_watch_prints_one_line_per_summary_in_order(self):
        r = self.run_py("-m", "stereoflow_client", "watch", "--pub", self.daemon.pub,
                        "--count", "5", "--json", "--timeout", str(10 * WAIT_SCALE))
        self.assertEqual(r.returncode, 0, r.stderr)
        lines = [json.loads(x) for x in r.stdout.splitlines()]
        self.assertEqual(len(lines), 5)
        seqs = [d["sequence"] for d in lines]
        self.assertEqual(seqs, sorted(seqs))
        self.assertTrue(all(d["topic"] == "flow.summary" for d in lines))

    def test_watch_points_reports_the_blob(self):
        r = self.run_py("-m", "stereoflow_client", "watch", "--pub", self.daemon.pub,
                        "--count", "3", "--points", "--timeout", str(10 * WAIT_SCALE))
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertEqual(len(r.stdout.splitlines()), 3)
        self.assertIn("blob=", r.stdout)

    def test_watch_without_a_daemon_exits_1_naming_the_endpoint(self):
        ep = f"ipc://{self.tmp.name}/nobody.sock"
        r = self.run_py("-m", "stereoflow_client", "watch", "--pub", ep, "--timeout", "0.3")
        self.assertEqual(r.returncode, 1)
        self.assertIn(ep, r.stderr)

    def test_status_answers_and_usage_errors_exit_2(self):
        r = self.run_py("-m", "stereoflow_client", "status", "--pub", self.daemon.pub,
                        "--control", self.daemon.control, "--json")
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertIsInstance(json.loads(r.stdout), dict)
        r = self.run_py("-m", "stereoflow_client", "watch", "--count", "-1")
        self.assertEqual(r.returncode, 2)
        r = self.run_py("-m", "stereoflow_client")
        self.assertEqual(r.returncode, 2)

    def test_record_and_plot_examples(self):
        csv_path = os.path.join(self.tmp.name, "summaries.csv")
        png_path = os.path.join(self.tmp.name, "summaries.png")
        ex = os.path.join(SRC, "examples")
        r = self.run_py(os.path.join(ex, "record_summaries.py"), csv_path, "--seconds",
                        str(2 * max(WAIT_SCALE, test_client.SLOW_MOTION)), "--pub",
                        self.daemon.pub, "--control", self.daemon.control)
        self.assertEqual(r.returncode, 0, r.stderr)
        with open(csv_path) as f:
            self.assertGreater(len(f.readlines()), 3)
        has_mpl = self.run_py("-c", "import matplotlib").returncode == 0
        if not has_mpl:
            self.skipTest("matplotlib is not installed (python3-matplotlib): plot not checked")
        r = self.run_py(os.path.join(ex, "plot_summaries.py"), csv_path, png_path)
        self.assertEqual(r.returncode, 0, r.stderr)
        with open(png_path, "rb") as f:
            self.assertEqual(f.read(8), b"\x89PNG\r\n\x1a\n")


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--daemon", required=True, help="path of the stereoflowd executable")
    ap.add_argument("--proto-dir", required=True, help="the repository's proto/ folder")
    args, rest = ap.parse_known_args()
    test_client.DAEMON = args.daemon
    PROTO_DIR = args.proto_dir
    unittest.main(argv=[sys.argv[0]] + rest, verbosity=2)
