"""``python -m sb3_dex.zoo COMMAND ARGS``: rl-zoo3's commands with sb3-dex registered, whatever the install.

``train``, ``enjoy``, ``record_video`` and ``record_training`` take exactly rl-zoo3's arguments, for example
``python -m sb3_dex.zoo train --algo dex --env NeedlePick-v0``. ``hyperparams [ALGO]`` prints the folder of the
packaged hyperparameter files, or the path of ``ALGO``'s (for ``--conf-file``).
"""

from __future__ import annotations

import contextlib
import runpy
import subprocess
import sys
from collections.abc import Iterator, Sequence
from typing import Any

#: command -> rl-zoo3 module run as ``__main__``
COMMANDS = {
    "train": "rl_zoo3.train",
    "enjoy": "rl_zoo3.enjoy",
    "record_video": "rl_zoo3.record_video",
    "record_training": "rl_zoo3.record_training",
}

USAGE = f"usage: python -m sb3_dex.zoo {{{','.join([*COMMANDS, 'hyperparams'])}}} [rl-zoo3 arguments ...]"


def rewrite_record_video_call(command: Sequence[str]) -> list[str]:
    """rl-zoo3's ``record_training`` runs ``python -m rl_zoo3.record_video``, i.e. the ``python`` on PATH, without
    sb3-dex: run this interpreter's ``-m sb3_dex.zoo record_video`` instead. Other commands are left alone."""
    command = list(command)
    if command[:3] == ["python", "-m", "rl_zoo3.record_video"]:
        return [sys.executable, "-m", "sb3_dex.zoo", "record_video", *command[3:]]
    return command


@contextlib.contextmanager
def _record_video_in_this_interpreter() -> Iterator[None]:
    call = subprocess.call

    def patched(args: Any, *rest: Any, **kwargs: Any) -> int:
        if isinstance(args, (list, tuple)):
            args = rewrite_record_video_call(args)
        return call(args, *rest, **kwargs)

    subprocess.call = patched
    try:
        yield
    finally:
        subprocess.call = call


def main(argv: Sequence[str] | None = None) -> int:
    """Run an rl-zoo3 command with sb3-dex registered.

    :param argv: the command and its arguments (default ``sys.argv[1:]``)
    :return: the exit code
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE)
        print(__doc__)
        return 0
    command, arguments = argv[0], argv[1:]
    if command == "hyperparams":
        from sb3_dex.zoo import hyperparams_dir

        folder = hyperparams_dir()
        path = folder / f"{arguments[0]}.yml" if arguments else folder
        if not path.exists():
            print(
                f"error: sb3-dex ships no {path.name} (files: {sorted(p.name for p in folder.glob('*.yml'))})", file=sys.stderr
            )
            return 2
        print(path)
        return 0
    if command not in COMMANDS:
        print(f"error: unknown command {command!r}\n{USAGE}", file=sys.stderr)
        return 2

    from sb3_dex.zoo import register_all

    register_all()
    sys.argv = [f"python -m sb3_dex.zoo {command}", *arguments]
    spawns = _record_video_in_this_interpreter() if command == "record_training" else contextlib.nullcontext()
    with spawns:
        runpy.run_module(COMMANDS[command], run_name="__main__")
    return 0


if __name__ == "__main__":
    sys.exit(main())
