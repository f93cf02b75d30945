"""pip install support: the protobuf stubs (locd/v1/*_pb2*.py) are not in the source tree.

- In the build tree (build/clients/python, staged by the CMake target locd_python) they are
  already generated: `pip install build/clients/python` just packages them.
- From the source tree (`pip install clients/python`) build_py generates them into the wheel
  with Debian's protoc and grpc_python_plugin from ../../proto (override: LOCD_PROTO_DIR,
  PROTOC, GRPC_PYTHON_PLUGIN).
"""

import os
import subprocess

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = os.path.dirname(os.path.abspath(__file__))
PROTOS = ["resources", "events", "ingest", "admin", "query", "watch"]


class BuildPyWithStubs(build_py):
    def run(self):
        super().run()
        if STAGED:
            return  # staged by the CMake build, copied by build_py above
        proto_dir = os.environ.get("LOCD_PROTO_DIR", os.path.join(HERE, "..", "..", "proto"))
        out = self.build_lib
        os.makedirs(os.path.join(out, "locd", "v1"), exist_ok=True)
        subprocess.check_call(
            [os.environ.get("PROTOC", "/usr/bin/protoc"),
             "--proto_path=" + proto_dir, "--proto_path=/usr/include",
             "--python_out=" + out, "--grpc_out=" + out,
             "--plugin=protoc-gen-grpc=" +
             os.environ.get("GRPC_PYTHON_PLUGIN", "/usr/bin/grpc_python_plugin")]
            + [os.path.join(proto_dir, "locd", "v1", p + ".proto") for p in PROTOS])
        open(os.path.join(out, "locd", "v1", "__init__.py"), "a").close()


STAGED = os.path.exists(os.path.join(HERE, "locd", "v1", "admin_pb2.py"))
setup(packages=["locd", "locd.v1"] if STAGED else ["locd"],
      cmdclass={"build_py": BuildPyWithStubs})
