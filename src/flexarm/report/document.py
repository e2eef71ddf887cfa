"""[report] A tiny document model rendered to both Markdown and self-contained HTML (no dependencies, no scripts)."""

from __future__ import annotations

import html
import re
from dataclasses import dataclass, field

__all__ = ["Document"]

_CSS = """
body { font-family: -apple-system, "Segoe UI", Roboto, Helvetica, Arial, sans-serif; margin: 0 auto;
       max-width: 1250px; padding: 1em 2em 4em; color: #1d1d1f; line-height: 1.45; }
h1 { font-size: 1.7em; border-bottom: 2px solid #ddd; padding-bottom: .3em; }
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
.verdict-does-not-hold-diverged { color: #b3261e; font-weight: 600; }
.verdict-not-evaluated { color: #555; font-weight: 600; }
.diverged { color: #b3261e; }
.note { background: #fff8e1; border-left: 4px solid #f0b400; padding: .6em 1em; }
"""


def _inline_html(text: str) -> str:
    """Escape, then render `code` and **bold**."""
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
    if t == "does not hold (diverged)":
        return "verdict-does-not-hold-diverged"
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

    def p(self, text: str, cls: str | None = None):
        self.blocks.append(("p", text, cls))

    def ul(self, items):
        self.blocks.append(("ul", list(items)))

    def pre(self, text: str):
        self.blocks.append(("pre", text))

    def table(self, headers, rows, caption: str | None = None, verdict_column: int | None = None):
        self.blocks.append(("table", list(headers), [list(map(str, r)) for r in rows], caption, verdict_column))

    def img(self, src: str, alt: str, caption: str):
        self.blocks.append(("img", src, alt, caption))

    # ------------------------------------------------------------------ renderers
    def markdown(self) -> str:
        out = [f"# {self.title}", ""]
        for b in self.blocks:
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
                _, headers, rows, caption, _v = b
                if caption:
                    out += [f"**{caption}**", ""]
                out.append("| " + " | ".join(_md_cell(h) for h in headers) + " |")
                out.append("|" + "---|" * len(headers))
                out += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in rows]
                out.append("")
            elif kind == "img":
                _, src, alt, caption = b
                out += [f"![{alt}]({src})", "", f"*{caption}*", ""]
        return "\n".join(out).rstrip() + "\n"

    def html(self) -> str:
        out = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
               '<meta name="viewport" content="width=device-width, initial-scale=1">',
               f"<title>{html.escape(self.title)}</title>", f"<style>{_CSS}</style>", "</head>", "<body>",
               f"<h1>{html.escape(self.title)}</h1>"]
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                level = min(6, b[1] + 1)
                anchor = re.sub(r"[^a-z0-9]+", "-", b[2].lower()).strip("-")
                out.append(f'<h{level} id="{anchor}">{_inline_html(b[2])}</h{level}>')
            elif kind == "p":
                cls = f' class="{b[2]}"' if b[2] else ""
                out.append(f"<p{cls}>{_inline_html(b[1])}</p>")
            elif kind == "ul":
                out.append("<ul>" + "".join(f"<li>{_inline_html(i)}</li>" for i in b[1]) + "</ul>")
            elif kind == "pre":
                out.append(f"<pre>{html.escape(b[1])}</pre>")
            elif kind == "table":
                _, headers, rows, caption, vcol = b
                out.append("<table>")
                if caption:
                    out.append(f"<caption>{_inline_html(caption)}</caption>")
                out.append("<thead><tr>" + "".join(f"<th>{_inline_html(h)}</th>" for h in headers) + "</tr></thead>")
                out.append("<tbody>")
                for r in rows:
                    cells = []
                    for k, c in enumerate(r):
                        short = len(c) <= 40  # status cells, not long evidence texts
                        cls = _verdict_class(c) if k == vcol else ("diverged" if short and "diverged" in c.lower() else "")
                        attr = f' class="{cls}"' if cls else ""
                        cells.append(f"<td{attr}>{_inline_html(c)}</td>")
                    out.append("<tr>" + "".join(cells) + "</tr>")
                out.append("</tbody></table>")
            elif kind == "img":
                _, src, alt, caption = b
                out.append(f'<figure><img src="{html.escape(src)}" alt="{html.escape(alt)}">'
                           f"<figcaption>{_inline_html(caption)}</figcaption></figure>")
        out += ["</body>", "</html>"]
        return "\n".join(out) + "\n"
