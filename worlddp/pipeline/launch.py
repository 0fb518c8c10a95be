"""How a recipe run is started: a fresh interpreter per run (``exec``, what a user types), or a fork of one
server process that imported the recipes once (``forkserver``).

A fresh interpreter spends about 6 s of a 2-core CPU importing torch, tensordict and torchrl before a recipe
starts; that is nothing beside a real stage, but most of a toy one (the test suite's micro pipelines have 29
stages of a few seconds each). A forked run is the same ``python -m worlddp.recipes.NAME ARGS`` in its own
process (its own argv, working directory, stdout, stderr and exit status) without the imports.
"""

from __future__ import annotations

import multiprocessing
import os
import runpy
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

LAUNCHES = ("exec", "forkserver")
RECIPE_MODULES = (  # imported once by the fork server
    "worlddp.recipes.collect",
    "worlddp.recipes.train",
    "worlddp.recipes.encode",
    "worlddp.recipes.evaluate",
)


class ForkedRecipe:
    """One recipe run forked from the server, read like a ``subprocess.Popen``: ``poll()``, ``wait()``,
    ``returncode`` (negative: killed by that signal), ``kill()``."""

    def __init__(self, process: multiprocessing.process.BaseProcess):
        self._process = process

    @property
    def returncode(self) -> int | None:
        return self._process.exitcode

    def poll(self) -> int | None:
        return self._process.exitcode

    def wait(self, timeout: float | None = None) -> int:
        self._process.join(timeout)
        if self._process.exitcode is None:
            raise subprocess.TimeoutExpired(self._process.name, timeout)
        return self._process.exitcode

    def kill(self) -> None:
        self._process.kill()
        self._process.join()


class RecipeForkServer:
    """Starts ``python -m MODULE ARGS`` as forks of a server process that imported ``RECIPE_MODULES`` when it
    started (Python's ``forkserver``, one per process: a fresh interpreter, so nothing the caller did to torch's
    threads is inherited; it starts with the first run)."""

    def __init__(self):
        self._context = multiprocessing.get_context("forkserver")
        self._context.set_forkserver_preload(list(RECIPE_MODULES))

    def start(self, module: str, args: Sequence[str], stdout: Path | None, stderr: Path, cwd: Path) -> ForkedRecipe:
        """Run ``module`` as ``__main__`` with ``args`` from ``cwd``; its stdout to ``stdout`` (None: discarded)
        and its stderr to ``stderr``."""
        process = self._context.Process(
            target=_run_module, args=(module, list(args), str(cwd), str(stdout or os.devnull), str(stderr))
        )
        process.start()
        return ForkedRecipe(process)


def _run_module(module: str, args: list[str], cwd: str, stdout: str, stderr: str) -> None:
    os.chdir(cwd)
    for fd, path in ((1, stdout), (2, stderr)):
        with open(path, "w") as stream:
            os.dup2(stream.fileno(), fd)
    sys.argv = [module, *args]
    sys.modules.pop(module, None)  # the server imported it as a module: run it afresh as __main__
    runpy.run_module(module, run_name="__main__", alter_sys=True)
