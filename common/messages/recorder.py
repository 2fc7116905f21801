"""Messages of the recorder: its status."""

from __future__ import annotations

from typing import ClassVar

from common.messages.base import Message, f_int, f_str, message

# --------------------------------------------------------------------------- ---- recorder
# The recorder's health on recorder/status (services/recorder, docs/recording.md).


@message
class RecorderStatus(Message):
    """What the recorder has written so far: its file, messages, channels and bytes (1 Hz wall)."""

    TYPE: ClassVar[str] = "RecorderStatus"

    file: str = f_str("the recording being written (path as the recorder sees it)", max_len=1024)
    messages: int = f_int("messages written so far (raw and JSON copies)")
    channels: int = f_int("MCAP channels written so far")
    bytes_written: int = f_int("bytes of the file written so far (closed chunks)", unit="B")
    queued: int = f_int("samples received but not yet written, at least (0: none known)")
    undecodable: int = f_int("payloads recorded raw only (not feeding messages, no JSON copy)")


# ---- end recorder
