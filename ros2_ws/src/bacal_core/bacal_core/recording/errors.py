"""The errors of reading and writing recordings: each message names the path and the problem."""

import os
from pathlib import Path

PathLike = str | os.PathLike[str]


class BagError(ValueError):
    """A recording cannot be opened, read or written; the message names the path and problem."""

    def __init__(self, path: PathLike, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f'{path}: {problem}')


class BagNotFoundError(BagError):
    """The path does not exist or holds no recording."""


class BagFormatError(BagError):
    """The file is not MCAP, or the directory is not a readable rosbag2 recording."""


class BagDecodeError(BagError):
    """A message cannot be decoded with the schema stored for its topic."""
