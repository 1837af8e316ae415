"""stereoflow_client: talk to stereoflowd from Python (pyzmq + protobuf).

    from stereoflow_client import Client, cone
    c = Client("tcp://127.0.0.1:5555", "tcp://127.0.0.1:5556")
    version = c.set_roi(cones=[cone((0, 0, 0.09), (0, 0, 1), 30, 0.25)])
    with c.subscribe(["flow.summary"]) as sub:
        topic, msg = sub.recv(timeout_s=1.0)
        print(msg.header.sequence, msg.summary.avg)

Needs the generated ``stereoflow.v1.*_pb2`` modules: ``pip install ./client/python`` builds
them into the package; in a build tree CMake writes them to ``<build>/client/python``
(``cmake --install`` puts both under share/stereoflow/python). ``python -m stereoflow_client
watch`` prints the published summaries.
"""

from .client import (DEFAULT_CONTROL, DEFAULT_PUB, TOPIC_AVOIDANCE, TOPIC_DEPTH_FLOW, TOPIC_FRAME,
                     TOPIC_OBJECTS, TOPIC_STATUS, TOPIC_SUMMARY, Client, CurveKeys,
                     StereoflowError, Subscriber, average_relative, box, cone, decode_fields,
                     decode_grid, decode_points, read_key_file)
from .arrays import grid_array, points_array, xyz

__all__ = [
    "Client", "Subscriber", "StereoflowError", "cone", "box", "decode_points", "average_relative",
    "DEFAULT_PUB", "DEFAULT_CONTROL", "TOPIC_FRAME", "TOPIC_SUMMARY", "TOPIC_STATUS",
    "TOPIC_DEPTH_FLOW", "TOPIC_OBJECTS", "TOPIC_AVOIDANCE", "decode_fields", "decode_grid",
    "points_array", "xyz", "grid_array", "CurveKeys", "read_key_file",
]
