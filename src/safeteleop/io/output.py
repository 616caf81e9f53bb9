"""A file being written: finished by ``close()``, which leaving its ``with`` calls."""

from __future__ import annotations

from abc import ABC, abstractmethod
from types import TracebackType
from typing import Self


class OutputFile(ABC):
    """A file a run writes, finished on every way out of its ``with``.

    Leaving the ``with`` for any reason (``KeyboardInterrupt`` included) calls
    :meth:`close`, so what was written up to then is kept as a finished file.
    """

    @abstractmethod
    def close(self) -> None:
        """Finish the file."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        self.close()
