"""A loop's recording stopped and read back once its files are finished (the tests of the loop's event log)."""

from __future__ import annotations

import time
from pathlib import Path

from exoffc_core.runtime import commands as C
from exoffc_core.runtime.recording_file import Recording, load_recording


def stop_and_load(loop, directory: Path, name: str = "session") -> Recording:
    """StopRecording on ``loop`` (a loop driven by the test, one tick at a time), then the recording as written."""
    stopping = loop.submit(C.StopRecording())
    loop.step()
    assert stopping.result(0).accepted
    for _ in range(500):  # the files are finished in the background
        if (directory / f"{name}.json").exists() and load_recording(directory / f"{name}.json").finished:
            break
        time.sleep(0.02)
    return load_recording(directory / f"{name}.json")
