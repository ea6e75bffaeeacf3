"""Report sections to text: one self-contained HTML page and its Markdown twin, and the files.

`write_report` reads the calibration file (and the truth), lays it out with
`bacal_core.report.sections.build_sections` and writes ``report.html`` and ``report.md`` from the
same sections. Figures are PNG data URIs and nothing is loaded from elsewhere, so the HTML file
opens anywhere, offline; inline math is HTML sub- and superscripts (TeX in the Markdown twin).
"""

import html
from pathlib import Path
import re
from typing import Sequence

from bacal_core.files.calfile import Calibration
from bacal_core.files.truth import read_truth, Truth, TruthError
from bacal_core.report.content import from_calibration, load_calibration, ReportError
from bacal_core.report.sections import build_sections, Section

TITLE = 'bacal calibration report'

_CSS = """
body{font-family:system-ui,sans-serif;max-width:1000px;margin:2em auto;padding:0 1em;color:#222;
line-height:1.4}h1{font-size:1.3em;color:#555;font-weight:600;margin-bottom:0.4em}
section{margin:1.6em 0}h2{border-bottom:1px solid #ddd;padding-bottom:0.2em}
table{border-collapse:collapse;margin:0.6em 0}td,th{border:1px solid #ccc;padding:2px 8px;
text-align:right;font-variant-numeric:tabular-nums}th{background:#f2f2f2;text-align:center}
td:first-child,.text-last td:last-child{text-align:left}.PASS,.FAIL{text-align:center}
.PASS{color:#11772b;font-weight:600}.FAIL{color:#b00;font-weight:700}img{max-width:100%}
figure{margin:1em 0}figcaption{color:#555;font-size:90%}
.math{font-style:italic;white-space:nowrap}.rm{font-style:normal}
.verdict{border:3px solid #888;border-radius:6px;padding:0.6em 1.2em;background:#f6f6f6}
.verdict h2{font-size:2em;margin:0.1em 0 0.3em;border:none}
.verdict p:first-of-type{font-size:1.15em;font-weight:600}
.accepted{border-color:#11772b;background:#eef8f0}.accepted h2{color:#11772b}
.rejected{border-color:#b00;background:#fdeeee}.rejected h2{color:#b00}
#provenance table{font-size:85%}
@page{size:A4;margin:15mm}
@media print{body{max-width:none;margin:0;font-size:10pt}h2{break-after:avoid}
figure,table,.verdict{break-inside:avoid}#provenance{break-before:page}
.verdict,th{-webkit-print-color-adjust:exact;print-color-adjust:exact}}
"""

_MATH = re.compile(r'\$([^$]+)\$')


def _group(tex: str, i: int) -> tuple[str, int]:
    """Return the argument at ``tex[i]`` of ``_``, ``^`` or a macro: a braced group or a char."""
    if i < len(tex) and tex[i] == '{':
        depth = 0
        for j in range(i, len(tex)):
            depth += {'{': 1, '}': -1}.get(tex[j], 0)
            if depth == 0:
                return tex[i + 1:j], j + 1
        return tex[i + 1:], len(tex)
    return tex[i:i + 1], i + 1


def _tex_html(tex: str) -> str:
    r"""Return HTML for the TeX subset of `Section`: ``_``, ``^``, braces, ``\,``, ``\mathrm``."""
    out, i = [], 0
    while i < len(tex):
        ch = tex[i]
        if ch in '_^':
            arg, i = _group(tex, i + 1)
            tag = 'sub' if ch == '_' else 'sup'
            out.append(f'<{tag}>{_tex_html(arg)}</{tag}>')
        elif tex.startswith('\\,', i):
            out.append('\u2009')
            i += 2
        elif tex.startswith('\\mathrm', i):
            arg, i = _group(tex, i + len('\\mathrm'))
            out.append(f'<span class="rm">{html.escape(arg, quote=False)}</span>')
        elif ch in '{}':
            i += 1
        else:
            out.append(html.escape(ch, quote=False))
            i += 1
    return ''.join(out)


def inline_html(text: str) -> str:
    """Return ``text`` as HTML: escaped, with its ``$...$`` spans as sub- and superscripts."""
    out, pos = [], 0
    for m in _MATH.finditer(text):
        out.append(html.escape(text[pos:m.start()], quote=False))
        out.append(f'<span class="math">{_tex_html(m.group(1))}</span>')
        pos = m.end()
    out.append(html.escape(text[pos:], quote=False))
    return ''.join(out)


#: A cell that reads as a number (right-aligned): a value, a limit, a verdict or a dash.
_NUMERIC = re.compile(r'^([-+≤±|z ]*[0-9.]+(e[-+]?[0-9]+)?[ °″%()0-9a-z/.]*|PASS|FAIL|—|yes|no)$')


def _cell(text: str) -> str:
    if text in ('PASS', 'FAIL'):
        return f'<td class="{text}">{text}</td>'
    return f'<td>{inline_html(text)}</td>'


def _plain_title(text: str) -> str:
    return re.sub(r'<[^>]+>', '', inline_html(text))


def render_html(sections: Sequence[Section], title: str = TITLE) -> str:
    """Render sections as one self-contained HTML page (figures as data URIs)."""
    out = ['<!DOCTYPE html>', '<html lang="en"><head><meta charset="utf-8">',
           '<meta name="viewport" content="width=device-width, initial-scale=1">',
           f'<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>',
           f'<h1>{html.escape(title)}</h1>']
    for sec in sections:
        tone = f' class="verdict {sec.tone}"' if sec.tone else ''
        out.append(f'<section id="{sec.anchor}"{tone}><h2>{inline_html(sec.title)}</h2>')
        for kind, block in sec.blocks:
            if kind == 'p':
                out.append(f'<p>{inline_html(block)}</p>')
            elif kind == 'table':
                header, rows = block
                last = {row[-1] for row in rows if row}
                wide = any(not _NUMERIC.match(c) for c in last)
                out.append(('<table class="text-last">' if wide else '<table>') + '<tr>'
                           + ''.join(f'<th>{inline_html(h)}</th>' for h in header) + '</tr>')
                for row in rows:
                    out.append('<tr>' + ''.join(_cell(c) for c in row) + '</tr>')
                out.append('</table>')
            else:
                caption, uri = block
                out.append(f'<figure><img alt="{html.escape(_plain_title(caption))}" '
                           f'src="{uri}"><figcaption>{inline_html(caption)}</figcaption>'
                           '</figure>')
        out.append('</section>')
    out.append('</body></html>')
    return '\n'.join(out) + '\n'


def render_markdown(sections: Sequence[Section], title: str = TITLE) -> str:
    """Render the Markdown twin of the same sections (figures as data-URI images, math as TeX)."""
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
