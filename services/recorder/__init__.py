"""The MCAP recorder (``feeding-recorder``) and replay (``feeding replay``).

``node``: the subscriber that feeds the recording core (common.recording); ``__main__``: the recorder
CLI; ``replay``: republishing a recording. See docs/recording.md.
"""
