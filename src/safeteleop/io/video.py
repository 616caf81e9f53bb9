"""Video of a flight from a camera: MP4 through imageio-ffmpeg, or numbered PNG frames.

``imageio-ffmpeg`` (the ``video`` extra) brings its own ffmpeg binary; without it
the frames are written as PNG files in a folder next to the requested path.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from safeteleop.io.output import OutputFile


class VideoWriter(OutputFile):
    """Write RGB frames to ``path`` (``.mp4``), falling back to PNG frames.

    Parameters
    ----------
    path : str or pathlib.Path
        The MP4 file to write.
    fps : float
        Frames per second.
    size : tuple of int
        ``(width, height)`` of every frame.
    """

    def __init__(self, path: str | Path, fps: float, size: tuple[int, int]) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fps = fps
        self.size = size
        self.frames = 0
        self._writer: Any = None
        try:
            import imageio_ffmpeg
        except ImportError:
            self.folder: Path | None = self.path.with_suffix("")
            logging.getLogger(__name__).warning(
                "imageio-ffmpeg is not installed: writing PNG frames to %s/ instead of %s "
                "(pip install 'safeteleop[video]'; in a clone, make demo installs it)",
                self.folder,
                self.path,
            )
            self.folder.mkdir(parents=True, exist_ok=True)
            self.written = self.folder
        else:
            self.folder = None
            self._writer = imageio_ffmpeg.write_frames(
                str(self.path),
                size,
                fps=fps,
                codec="libx264",
                quality=7,
                macro_block_size=8,
                output_params=["-pix_fmt", "yuv420p"],
            )
            self._writer.send(None)
            self.written = self.path

    def add(self, frame: np.ndarray) -> None:
        """Append one ``(height, width, 3)`` ``uint8`` frame.

        Parameters
        ----------
        frame : numpy.ndarray
            The image.
        """
        if self._writer is not None:
            self._writer.send(np.ascontiguousarray(frame))
        else:
            from matplotlib import image

            assert self.folder is not None
            image.imsave(self.folder / f"frame_{self.frames:05d}.png", frame)
        self.frames += 1

    def close(self) -> None:
        """Finish the file."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
