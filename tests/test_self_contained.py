"""The repository carries its own specification: nothing points outside it, references resolve.

A clone with nothing beside it must build, test and read: no file names a path beside the
checkout, and every ``docs/<page>.md §N`` cited in code or docs names a heading of that page.
"""

from pathlib import Path
import re
import subprocess

REPO = Path(__file__).resolve().parents[1]
# spelled in pieces, so this file does not name what it looks for
OUTSIDE = re.compile('|'.join((r'\.\./' + 'shared', 'shared/' + 'docs', 'shared/' + 'data',
                               'BACAL_' + 'SHARED_DIR', 'METHOD' + r'\.md',
                               'ARCHITECTURE' + r'\.md', 'LAYOUT-' + 'REVIEW')))
REFERENCE = re.compile(r'docs/(method|interface|DESIGN)\.md,? (?:§|section )([0-9]+(?:\.[0-9]+)*)')
HEADING = re.compile(r'^#{2,4} ([0-9]+(?:\.[0-9]+)*)\.? ', re.MULTILINE)


def tracked_text_files() -> list[Path]:
    names = subprocess.run(['git', 'ls-files', '-z'], cwd=REPO, capture_output=True,
                           check=True).stdout.decode().split('\0')
    paths = [REPO / n for n in names if n and not n.endswith(('.lock', '.png', '.json'))]
    return [p for p in paths if p.is_file()]


def test_no_file_refers_outside_the_repository():
    bad = []
    for path in tracked_text_files():
        for number, line in enumerate(path.read_text(errors='replace').splitlines(), 1):
            if OUTSIDE.search(line):
                bad.append(f'{path.relative_to(REPO)}:{number}: {line.strip()[:90]}')
    assert not bad, '\n'.join(bad)


def headings(page: str) -> set[str]:
    text = (REPO / 'docs' / f'{page}.md').read_text()
    return set(HEADING.findall(text))


def test_every_docs_section_reference_resolves():
    known = {page: headings(page) for page in ('method', 'interface', 'DESIGN')}
    bad = []
    for path in tracked_text_files():
        for page, section in REFERENCE.findall(path.read_text(errors='replace')):
            if section not in known[page]:
                bad.append(f'{path.relative_to(REPO)}: docs/{page}.md §{section}')
    assert not bad, 'no such section:\n' + '\n'.join(sorted(set(bad)))


def test_the_reference_check_sees_the_headings():
    assert {'1.5', '4.8', '6.2'} <= headings('method')
    assert {'1', '3'} <= headings('interface')
