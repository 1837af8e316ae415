"""Builds the package with the protobuf modules generated from the repository's .proto files.

The .proto files are found in ``STEREOFLOW_PROTO_DIR`` or, by default, in ``../../proto`` (the
repository this directory belongs to); ``protoc`` is taken from ``PROTOC`` or the PATH (Debian's
``protobuf-compiler``). The generated ``stereoflow.v1.*_pb2`` modules go into the built package
only, never into the source tree.
"""

import glob
import os
import shutil
import subprocess

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = os.path.dirname(os.path.abspath(__file__))


class BuildWithProtos(build_py):
    def run(self):
        super().run()
        proto_root = os.environ.get("STEREOFLOW_PROTO_DIR",
                                    os.path.join(HERE, "..", "..", "proto"))
        protos = sorted(glob.glob(os.path.join(proto_root, "stereoflow", "v1", "*.proto")))
        if not protos:
            raise SystemExit(f"stereoflow-client: no stereoflow/v1/*.proto under {proto_root} "
                             "(set STEREOFLOW_PROTO_DIR to the repository's proto/ folder)")
        protoc = os.environ.get("PROTOC") or shutil.which("protoc")
        if not protoc:
            raise SystemExit("stereoflow-client: protoc not found (apt install protobuf-compiler, "
                             "or set PROTOC)")
        out = self.build_lib
        subprocess.check_call([protoc, f"--python_out={out}", "-I", proto_root, *protos])
        for pkg in ("stereoflow", os.path.join("stereoflow", "v1")):
            init = os.path.join(out, pkg, "__init__.py")
            if not os.path.exists(init):
                with open(init, "w") as f:
                    f.write('"""Generated from proto/stereoflow (protoc --python_out)."""\n')


setup(cmdclass={"build_py": BuildWithProtos})
