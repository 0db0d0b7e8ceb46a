"""The microphone's sound: its config and events (`config`), pure-numpy synthesis (`synth`), and the
`Microphone` that turns PyBullet's contacts into sound on the simulation clock (`microphone`).

`Microphone` is imported on first use, so that the synthesis and the config load without PyBullet.
"""

from __future__ import annotations

from twin.audio.config import AudioConfig, SoundEvent

__all__ = ["AudioConfig", "Microphone", "SoundEvent"]


def __getattr__(name: str):
    if name == "Microphone":
        from twin.audio.microphone import Microphone

        return Microphone
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
