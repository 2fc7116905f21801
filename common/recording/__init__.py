"""The recording format, shared by the recorder, replay and the report: MCAP of the bus's msgpack envelopes.

``core``: MCAP writing, the channel registry, reading cut files (no Zenoh); ``files``: recordings on disk
(finished or cut, recovery, continuing); ``scene3d``: the typed 3D channels (Foxglove's SceneUpdate and
FrameTransforms) written beside the joint states, shared with the live viz. See docs/recording.md.
"""
