"""``./bacal bench``: every benchmark listed, with its committed results; a run writes both."""

import json
import os
from pathlib import Path
import subprocess

import pytest

REPO = Path(__file__).resolve().parents[1]
BENCH = REPO / 'bench'
#: What every bench/<name>.json holds (bench/benchlib.py).
KEYS = {'name', 'date', 'machine', 'command', 'figures'}


def benchmarks() -> list[str]:
    return sorted(p.stem for p in BENCH.glob('*.py')
                  if p.stem != 'benchlib' and not p.stem.startswith('_'))


def bacal(*args: str, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(REPO / 'bacal'), *args], capture_output=True, text=True,
                          env={**os.environ, **env}, timeout=600)


def test_the_listing_names_every_benchmark_with_its_summary():
    done = bacal('bench')
    assert done.returncode == 0, done.stderr
    listed = {line.split()[0]: line.split(None, 1)[1] for line in done.stdout.splitlines()
              if line.startswith('  ')}
    assert sorted(listed) == benchmarks()
    for name, summary in listed.items():
        text = (BENCH / f'{name}.py').read_text()
        assert summary.strip() in text, name


@pytest.mark.parametrize('name', benchmarks())
def test_every_benchmark_has_its_committed_markdown_and_json(name):
    assert (BENCH / f'{name}.md').is_file(), f'bench/{name}.md is missing'
    doc = json.loads((BENCH / f'{name}.json').read_text())
    assert KEYS <= set(doc), f'bench/{name}.json lacks {KEYS - set(doc)}'
    assert doc['name'] == name
    assert doc['figures'], f'bench/{name}.json has no figures'


def test_an_unknown_benchmark_is_one_line_and_exit_2():
    done = bacal('bench', 'no_such_benchmark')
    assert done.returncode == 2
    assert done.stderr.count('\n') == 1 and 'no_such_benchmark' in done.stderr


def test_a_benchmark_run_through_the_front_door_writes_both_files(tmp_path):
    script = BENCH / '_tiny_test_bench.py'
    script.write_text('"""Measure nothing: the front door test\'s own benchmark."""\n'
                      'import sys\n'
                      'import benchlib\n'
                      "benchlib.write_results('_tiny_test_bench', {'argv': sys.argv[1:]}, "
                      "'| a | b |')\n")
    try:
        done = bacal('bench', '_tiny_test_bench', BACAL_BENCH_OUT=str(tmp_path))
        assert done.returncode == 2, 'a helper (bench/_*.py) is no benchmark'
        script = script.rename(BENCH / 'tinytestbench.py')
        script.write_text(script.read_text().replace('_tiny_test_bench', 'tinytestbench'))
        done = bacal('bench', 'tinytestbench', '--flag', '3', BACAL_BENCH_OUT=str(tmp_path))
    finally:
        script.unlink()
    assert done.returncode == 0, done.stderr
    doc = json.loads((tmp_path / 'tinytestbench.json').read_text())
    assert KEYS <= set(doc)
    assert doc['command'] == './bacal bench tinytestbench --flag 3'
    assert doc['figures'] == {'argv': ['--flag', '3']}
    markdown = (tmp_path / 'tinytestbench.md').read_text()
    assert '`./bacal bench tinytestbench --flag 3`' in markdown and '| a | b |' in markdown
    assert not (BENCH / 'tinytestbench.json').exists()
