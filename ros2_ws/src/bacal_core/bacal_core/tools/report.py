"""``./bacal report CAL.yaml [--truth T.yaml] -o report.html``: a report for any calibration file.

The same report the demo writes, for a calibration file made by a live run, a replay or another
machine. Exit status 0 on success; on failure 1 and one line on stderr that names the problem.
"""

import argparse
from pathlib import Path
import sys

from bacal_core.report.content import ReportError
from bacal_core.report.render import write_report
from bacal_core.tools.cli import ArgumentParser


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = ArgumentParser(prog='report', description=__doc__.splitlines()[0])
    parser.add_argument('calibration', type=Path, help='calibration file (bacal-calibration/1)')
    parser.add_argument('--truth', type=Path, default=None,
                        help='simulated truth YAML of the virtual stand (optional)')
    parser.add_argument('-o', '--output', type=Path, required=True,
                        help='HTML report to write; the Markdown twin goes beside it (.md)')
    parser.add_argument('--no-markdown', action='store_true', help='write the HTML only')
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    for what, path in (('calibration', args.calibration), ('truth', args.truth)):
        if path is not None and not path.is_file():
            print(f'report: {what} file {path} does not exist', file=sys.stderr)
            return 1
    try:
        written = write_report(args.calibration, args.output, truth=args.truth,
                               markdown=not args.no_markdown)
    except ReportError as exc:
        print(f'report: {exc}', file=sys.stderr)
        return 1
    except OSError as exc:
        print(f'report: cannot write {args.output}: {exc.strerror}', file=sys.stderr)
        return 1
    for path in written:
        print(f'report written: {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
