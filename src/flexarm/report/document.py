"""[report] A tiny document model rendered to both Markdown and self-contained HTML (no scripts).

Blocks: headings (with anchors), paragraphs, lists, tables, images, a table of contents (:meth:`Document.toc`)
and side-by-side columns (:meth:`Document.columns`, rendered one after the other in Markdown).
"""

from __future__ import annotations

import html
import re
from dataclasses import dataclass, field

__all__ = ["Document", "anchor"]

_CSS = """
body { font-family: -apple-system, "Segoe UI", Roboto, Helvetica, Arial, sans-serif; margin: 0 auto;
       max-width: 1250px; padding: .4em 1.5em 4em; color: #1d1d1f; line-height: 1.45; }
h1 { font-size: 1.3em; margin: .3em 0 .2em; border-bottom: 2px solid #ddd; padding-bottom: .15em; }
h2 { font-size: 1.35em; margin-top: 2em; border-bottom: 1px solid #eee; padding-bottom: .2em; }
h3 { font-size: 1.1em; margin-top: 1.5em; }
table { border-collapse: collapse; margin: .8em 0 1.2em; font-size: .86em; }
th, td { border: 1px solid #ccc; padding: .25em .5em; vertical-align: top; text-align: left; }
th { background: #f3f3f3; }
tr:nth-child(even) td { background: #fafafa; }
caption { caption-side: top; text-align: left; font-weight: 600; padding-bottom: .3em; }
figure { margin: 1.2em 0 2em; }
figure img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: .9em; color: #333; margin-top: .3em; }
code, pre { font-family: "SFMono-Regular", Consolas, "Liberation Mono", monospace; font-size: .88em; }
pre { background: #f6f8fa; padding: .8em; overflow-x: auto; }
.verdict-holds { color: #116329; font-weight: 600; }
.verdict-does-not-hold { color: #9a6700; font-weight: 600; }
.verdict-not-testable { color: #b3261e; font-weight: 600; }
.verdict-not-evaluated { color: #555; font-weight: 600; }
.diverged { color: #b3261e; }
.note { background: #fff8e1; border-left: 4px solid #f0b400; padding: .6em 1em; }
.lead { margin: .25em 0; font-size: .92em; }
.counts { margin: .3em 0; font-size: .95em; }
.columns { display: flex; gap: 1.2em; align-items: flex-start; }
.columns > .col { flex: 1 1 0; min-width: 0; }
.columns > .col:first-child { flex: 0 0 auto; }
.columns table { margin: .3em 0; font-size: .8em; }
.columns th, .columns td { padding: .12em .35em; }
.columns figure { margin: .3em 0; }
.columns figcaption { font-size: .78em; margin-top: .1em; }
.columns p { margin: .3em 0; font-size: .82em; }
nav.toc { font-size: .85em; margin: .4em 0; padding: .3em .6em; background: #f6f8fa; border: 1px solid #e3e6ea; }
nav.toc a { margin-right: .9em; white-space: nowrap; }
td.one-line { white-space: nowrap; }
td.span { color: #333; font-size: .95em; background: #fff !important; border-top: none; padding-left: 2.2em; }
"""


def anchor(text: str) -> str:
    """The HTML id of a heading: lower case, runs of other characters replaced by '-'."""
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


def _inline_html(text: str) -> str:
    """Escape, then render `code`, **bold** and *emphasis*."""
    out = html.escape(text)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    out = re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", out)
    out = re.sub(r"(?<![\w*])\*([^*\s][^*]*)\*(?![\w*])", r"<em>\1</em>", out)
    return out


def _md_cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _verdict_class(text: str) -> str:
    t = text.strip().lower()
    if t == "holds":
        return "verdict-holds"
    if t.startswith("not testable"):
        return "verdict-not-testable"
    if t == "does not hold":
        return "verdict-does-not-hold"
    if t == "not evaluated":
        return "verdict-not-evaluated"
    return ""


@dataclass
class Document:
    title: str
    blocks: list = field(default_factory=list)

    def h(self, level: int, text: str):
        self.blocks.append(("h", level, text))

    def p(self, text: str, cls: str | None = None, id: str | None = None):
        self.blocks.append(("p", text, cls, id))

    def ul(self, items):
        self.blocks.append(("ul", list(items)))

    def pre(self, text: str):
        self.blocks.append(("pre", text))

    def table(self, headers, rows, caption: str | None = None, verdict_column: int | None = None,
              id: str | None = None, one_line_column: int | None = None):
        """A table; ``verdict_column`` cells are coloured by verdict, ``one_line_column`` cells never wrap.

        A row of a single cell spans the whole table in HTML (``one_line_column="span"``: such rows never
        wrap); in Markdown it becomes a row with the text in the first cell.
        """
        self.blocks.append(("table", list(headers), [list(map(str, r)) for r in rows], caption, verdict_column, id,
                            one_line_column))

    def img(self, src: str, alt: str, caption: str, id: str | None = None):
        self.blocks.append(("img", src, alt, caption, id))

    def toc(self, entries, id: str = "toc"):
        """A table of contents: ``entries`` of ``(heading text, label)``; links to the headings' anchors."""
        self.blocks.append(("toc", list(entries), id))

    def columns(self, *docs: "Document", id: str | None = None):
        """Side by side in HTML (the first column as wide as its content), one after the other in Markdown."""
        self.blocks.append(("columns", list(docs), id))

    # ------------------------------------------------------------------ renderers
    def markdown(self) -> str:
        out = [f"# {self.title}", ""]
        out += self._markdown_blocks(self.blocks)
        return "\n".join(out).rstrip() + "\n"

    @staticmethod
    def _markdown_blocks(blocks) -> list[str]:
        out = []
        for b in blocks:
            kind = b[0]
            if kind == "h":
                out += ["#" * (b[1] + 1) + " " + b[2], ""]
            elif kind == "p":
                out += [("> " if b[2] == "note" else "") + b[1], ""]
            elif kind == "ul":
                out += [f"- {item}" for item in b[1]] + [""]
            elif kind == "pre":
                out += ["```", b[1], "```", ""]
            elif kind == "table":
                _, headers, rows, caption = b[:4]
                if caption:
                    out += [f"**{caption}**", ""]
                out.append("| " + " | ".join(_md_cell(h) for h in headers) + " |")
                out.append("|" + "---|" * len(headers))
                out += ["| " + " | ".join(_md_cell(c) for c in (r if len(r) == len(headers) else
                                                               r + [""] * (len(headers) - len(r)))) + " |"
                        for r in rows]
                out.append("")
            elif kind == "img":
                _, src, alt, caption = b[:4]
                out += [f"![{alt}]({src})", "", f"*{caption}*", ""]
            elif kind == "toc":
                out += ["Contents: " + " · ".join(f"[{label}](#{anchor(text)})" for text, label in b[1]), ""]
            elif kind == "columns":
                for d in b[1]:
                    out += Document._markdown_blocks(d.blocks)
        return out

    def html(self) -> str:
        out = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
               '<meta name="viewport" content="width=device-width, initial-scale=1">',
               f"<title>{html.escape(self.title)}</title>", f"<style>{_CSS}</style>", "</head>", "<body>",
               f'<h1 id="top">{html.escape(self.title)}</h1>']
        out += self._html_blocks(self.blocks)
        out += ["</body>", "</html>"]
        return "\n".join(out) + "\n"

    @staticmethod
    def _html_blocks(blocks) -> list[str]:
        out = []
        for b in blocks:
            kind = b[0]
            if kind == "h":
                level = min(6, b[1] + 1)
                out.append(f'<h{level} id="{anchor(b[2])}">{_inline_html(b[2])}</h{level}>')
            elif kind == "p":
                _, text, cls, pid = b
                attr = (f' class="{cls}"' if cls else "") + (f' id="{pid}"' if pid else "")
                out.append(f"<p{attr}>{_inline_html(text)}</p>")
            elif kind == "ul":
                out.append("<ul>" + "".join(f"<li>{_inline_html(i)}</li>" for i in b[1]) + "</ul>")
            elif kind == "pre":
                out.append(f"<pre>{html.escape(b[1])}</pre>")
            elif kind == "table":
                _, headers, rows, caption, vcol, tid, lcol = b
                out.append(f'<table id="{tid}">' if tid else "<table>")
                if caption:
                    out.append(f"<caption>{_inline_html(caption)}</caption>")
                out.append("<thead><tr>" + "".join(f"<th>{_inline_html(h)}</th>" for h in headers) + "</tr></thead>")
                out.append("<tbody>")
                for r in rows:
                    if len(r) == 1 and len(headers) > 1:  # a row of one cell spans the table (see table())
                        cls = "span" + (" one-line" if lcol == "span" else "")
                        out.append(f'<tr><td colspan="{len(headers)}" class="{cls}">{_inline_html(r[0])}</td></tr>')
                        continue
                    cells = []
                    for k, c in enumerate(r):
                        short = len(c) <= 40  # status cells, not long evidence texts
                        classes = [_verdict_class(c) if k == vcol else
                                   ("diverged" if short and "diverged" in c.lower() else ""),
                                   "one-line" if k == lcol else ""]
                        cls = " ".join(x for x in classes if x)
                        attr = f' class="{cls}"' if cls else ""
                        cells.append(f"<td{attr}>{_inline_html(c)}</td>")
                    out.append("<tr>" + "".join(cells) + "</tr>")
                out.append("</tbody></table>")
            elif kind == "img":
                _, src, alt, caption, fid = b
                attr = f' id="{fid}"' if fid else ""
                out.append(f'<figure{attr}><img src="{html.escape(src)}" alt="{html.escape(alt)}">'
                           f"<figcaption>{_inline_html(caption)}</figcaption></figure>")
            elif kind == "toc":
                _, entries, tid = b
                links = "".join(f'<a href="#{anchor(text)}">{_inline_html(label)}</a>' for text, label in entries)
                out.append(f'<nav class="toc" id="{tid}"><strong>Contents:</strong> {links}</nav>')
            elif kind == "columns":
                _, docs, cid = b
                attr = f' id="{cid}"' if cid else ""
                out.append(f'<div class="columns"{attr}>')
                for d in docs:
                    out.append('<div class="col">' + "\n".join(Document._html_blocks(d.blocks)) + "</div>")
                out.append("</div>")
        return out
