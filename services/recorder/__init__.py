"""The MCAP recorder (``feeding-recorder``) and replay (``feeding replay``).

``core``: MCAP writing, channel registry, reading cut files (no Zenoh); ``files``: recordings on
disk (finished or cut, recovery, continuing); ``node``: the subscriber that feeds the core;
``__main__``: the recorder CLI; ``replay``: republishing a recording. See docs/recording.md.
"""
