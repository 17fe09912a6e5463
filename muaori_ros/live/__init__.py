"""Live view and control over the Foxglove WebSocket protocol (`muaori run SCENE --live`).

- `address`: where the server listens (HOST:PORT, loopback unless told otherwise).
- `schemas`: the ROS 2 message definitions (`ros2msg`) channels and services advertise.
- `gate`: what a viewer may send, checked on the server's threads, queued for the graph.
- `server`: the foxglove-sdk server (imported only when live mode is asked for).

The `live` node (muaori_ros.nodes.live) ties them to a running graph through the Runtime
port, so the same code serves `muaori run` and a ROS 2 graph.
"""
