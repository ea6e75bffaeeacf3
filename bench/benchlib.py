"""What every benchmark writes: a Markdown table and a JSON file with date, machine and command.

Each benchmark ``bench/<name>.py`` (run by ``./bacal bench <name>``) ends with one call::

    write_results('<name>', figures={...}, markdown='| table | ... |')

which writes ``bench/<name>.md`` (a header naming the date, the machine and the command, then the
benchmark's own Markdown) and ``bench/<name>.json`` (``name``, ``date``, ``machine``, ``command``,
``figures``). ``figures`` is the benchmark's measured numbers as plain JSON (dicts, lists, numbers,
strings); the Markdown is what a reader of the repository sees.
"""

from datetime import datetime, timezone
import json
import os
from pathlib import Path
import platform
import shlex
import sys
from typing import Any

BENCH = Path(__file__).resolve().parent


def machine() -> dict[str, Any]:
    """Describe the machine the figures were measured on: CPU, cores, memory, OS, Python."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    memory_gb = None
    try:
        for line in Path('/proc/meminfo').read_text().splitlines():
            if line.startswith('MemTotal:'):
                memory_gb = round(int(line.split()[1]) / 1024 ** 2, 1)
                break
    except OSError:
        pass
    return {'cpu': cpu, 'cores': os.cpu_count(), 'memory_gb': memory_gb,
            'os': f'{platform.system()} {platform.release()}',
            'python': platform.python_version()}


def command() -> str:
    """Return the command that reruns this benchmark as it was run."""
    name = os.environ.get('BACAL_BENCH_NAME')
    args = shlex.join(sys.argv[1:])
    if name:
        return f'./bacal bench {name}' + (f' {args}' if args else '')
    script = Path(sys.argv[0]).resolve()
    try:
        script = script.relative_to(BENCH.parent)
    except ValueError:
        pass
    return f'./bacal env -- python {script}' + (f' {args}' if args else '')


def write_results(name: str, figures: dict[str, Any], markdown: str,
                  out_dir: Path | None = None, title: str | None = None) -> tuple[Path, Path]:
    """
    Write ``<out_dir>/<name>.md`` and ``<out_dir>/<name>.json``.

    Parameters
    ----------
    name : str
        The benchmark's name, as ``./bacal bench`` knows it.
    figures : dict
        Measured numbers, JSON-serialisable.
    markdown : str
        The benchmark's tables and notes, placed under the common header.
    out_dir : Path, optional
        Where to write; default ``bench/`` (``BACAL_BENCH_OUT`` overrides it).
    title : str, optional
        First heading; default the name.

    Returns
    -------
    (Path, Path)
        The Markdown and the JSON file written.
    """
    out = Path(out_dir or os.environ.get('BACAL_BENCH_OUT') or BENCH)
    out.mkdir(parents=True, exist_ok=True)
    date = datetime.now(timezone.utc).strftime('%Y-%m-%dT%H:%M:%SZ')
    host = machine()
    cmd = command()
    head = (f'# {title or name}\n\n'
            f'Measured {date} on {host["cpu"]}, {host["cores"]} cores, {host["memory_gb"]} GB, '
            f'{host["os"]}, Python {host["python"]}.\n\n'
            f'Command: `{cmd}`\n\n')
    md_path = out / f'{name}.md'
    json_path = out / f'{name}.json'
    md_path.write_text(head + markdown.rstrip() + '\n')
    json_path.write_text(json.dumps({'name': name, 'date': date, 'machine': host,
                                     'command': cmd, 'figures': figures},
                                    indent=2, sort_keys=True) + '\n')
    return md_path, json_path
