"""``index.html`` of the report folder: every picture (relative paths) with the summary; no
script, style sheet or font from elsewhere."""

from __future__ import annotations

import html

__all__ = ["index_html"]

_STYLE = ("body{font-family:sans-serif;max-width:1200px;margin:1em auto;padding:0 1em;"
          "color:#222}img{max-width:100%;border:1px solid #ccc}pre{background:#f6f6f6;"
          "padding:.6em;overflow-x:auto;font-size:12px}figure{margin:1.2em 0}"
          "figcaption{font-size:14px;color:#444}.verdict{font-weight:bold}"
          ".half{display:inline-block;width:48%;vertical-align:top;margin-right:1%}")


def index_html(title: str, headline: str, summary: str, verdicts: dict, figures: list,
               notes: list) -> str:
    """The page.

    Parameters
    ----------
    title : str
    headline : str
        One line of key numbers, under the title.
    summary : str
        The calibration's printed summary (shown as is).
    verdicts : dict
        ``{camera: verdict}`` (:func:`rig.report.coverage.coverage_verdict`).
    figures : list of (str, str, bool)
        ``(relative path, caption, half width)``, in order.
    notes : list of str
        What the report could not draw, and why.
    """
    e = html.escape
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{e(title)}"
             f"</title><style>{_STYLE}</style></head><body><h1>{e(title)}</h1>"
             f"<p>{e(headline)}</p>",
             "<h2>Coverage</h2><ul>"]
    parts += [f"<li>{e(cam)}: <span class='verdict'>{e(v)}</span></li>"
              for cam, v in verdicts.items()]
    parts.append("</ul>")
    parts += [f"<p>{e(n)}</p>" for n in notes]
    for path, caption, half in figures:
        parts.append(f"<figure{' class=half' if half else ''}><img src='{e(path)}' "
                     f"alt='{e(caption)}'>"
                     f"<figcaption>{e(caption)}</figcaption></figure>")
    parts.append(f"<h2>Summary</h2><pre>{e(summary)}</pre></body></html>\n")
    return "\n".join(parts)
