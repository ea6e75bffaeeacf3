"""Report sections to text: one self-contained HTML page and its Markdown twin, and the files.

`write_report` reads the calibration file (and the truth), lays it out with
`bacal_core.report.sections.build_sections` and writes ``report.html`` and ``report.md`` from the
same sections. Figures are PNG data URIs, so the HTML file opens anywhere.
"""

import html
from pathlib import Path
from typing import Sequence

from bacal_core.files.calfile import Calibration
from bacal_core.files.truth import read_truth, Truth, TruthError
from bacal_core.report.content import from_calibration, load_calibration, ReportError
from bacal_core.report.sections import build_sections, Section

TITLE = 'bacal calibration report'

_CSS = """
body{font-family:system-ui,sans-serif;max-width:1000px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:0.6em 0}td,th{border:1px solid #ccc;padding:2px 8px;
text-align:right;font-variant-numeric:tabular-nums}th{background:#f2f2f2}td:first-child{
text-align:left}.PASS{color:#11772b;font-weight:600}.FAIL{color:#b00;font-weight:700}
img{max-width:100%}figure{margin:1em 0}figcaption{color:#555;font-size:90%}
"""


def render_html(sections: Sequence[Section], title: str = TITLE) -> str:
    """Render sections as one self-contained HTML page (figures as data URIs)."""
    out = ['<!DOCTYPE html>', '<html lang="en"><head><meta charset="utf-8">',
           f'<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>',
           f'<h1>{html.escape(title)}</h1>']
    for sec in sections:
        out.append(f'<h2>{html.escape(sec.title)}</h2>')
        for kind, block in sec.blocks:
            if kind == 'p':
                out.append(f'<p>{html.escape(block)}</p>')
            elif kind == 'table':
                header, rows = block
                out.append('<table><tr>' + ''.join(f'<th>{html.escape(h)}</th>'
                                                   for h in header) + '</tr>')
                for row in rows:
                    out.append('<tr>' + ''.join(
                        f'<td class="{c}">{c}</td>' if c in ('PASS', 'FAIL')
                        else f'<td>{html.escape(c, quote=False)}</td>'
                        for c in row) + '</tr>')
                out.append('</table>')
            else:
                caption, uri = block
                out.append(f'<figure><img alt="{html.escape(caption)}" src="{uri}">'
                           f'<figcaption>{html.escape(caption)}</figcaption></figure>')
    out.append('</body></html>')
    return '\n'.join(out) + '\n'


def render_markdown(sections: Sequence[Section], title: str = TITLE) -> str:
    """Render the Markdown twin of the same sections (figures as data-URI images)."""
    out = [f'# {title}', '']
    for sec in sections:
        out += [f'## {sec.title}', '']
        for kind, block in sec.blocks:
            if kind == 'p':
                out += [block, '']
            elif kind == 'table':
                header, rows = block
                out.append('| ' + ' | '.join(header) + ' |')
                out.append('|' + '---|' * len(header))
                out += ['| ' + ' | '.join(c.replace('|', '\\|') for c in row) + ' |'
                        for row in rows]
                out.append('')
            else:
                caption, uri = block
                out += [f'![{caption}]({uri})', '']
    return '\n'.join(out)


def write_report(calibration: str | Path | Calibration, output: str | Path,
                 truth: str | Path | Truth | None = None, markdown: bool = True) -> list[Path]:
    """
    Write ``output`` (HTML) and, if ``markdown``, its ``.md`` twin; return the paths written.

    Parameters
    ----------
    calibration : str, Path or Calibration
        The calibration file (path or text) or the file already read.
    output : str or Path
        Path of the HTML report; the Markdown twin goes beside it with the suffix ``.md``.
    truth : str, Path or Truth, optional
        The simulated truth (path, YAML text or already read).
    markdown : bool
        Also write the Markdown twin.

    Raises
    ------
    ReportError
        The calibration file or the truth cannot be reported on (named).
    """
    cal = calibration if isinstance(calibration, Calibration) else load_calibration(calibration)
    if truth is not None and not isinstance(truth, Truth):
        try:
            truth = read_truth(truth)
        except TruthError as exc:
            raise ReportError(f'truth: {exc}') from None
    sections = build_sections(from_calibration(cal, truth))
    out = Path(output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(render_html(sections))
    written = [out]
    if markdown:
        md = out.with_suffix('.md')
        md.write_text(render_markdown(sections))
        written.append(md)
    return written
