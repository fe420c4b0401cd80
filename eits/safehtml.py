"""Pages that run no script from data: escaping where text is rendered, a sanitiser for
whole pages, and a Content-Security-Policy that forbids script.

Three layers, each enough on its own for the payloads the tests use:

1. Text that comes from data (file names, warnings, errors, registry values, notes) is
   escaped where it is rendered: :func:`esc` in HTML, :func:`md` in Markdown (HTML
   special characters as entities and Markdown punctuation backslash-escaped, so no tag,
   link, emphasis or code span can be made from data), :func:`code` for a code span.
2. Every page is passed through :func:`sanitise_page` before it is written: the ammonia
   sanitiser (``nh3``, an allow-list over a parsed HTML tree) keeps text, tables, headings,
   lists, links and embedded ``data:image`` figures and the pages' own ``<style>``, and
   drops every script, event handler, ``javascript:`` or ``data:`` link, ``<iframe>``,
   ``<object>``, ``<embed>``, form, ``<base>`` and ``<meta>`` of the body.
3. Every page starts with :data:`CSP`, a Content-Security-Policy ``<meta>`` that forbids
   script of any origin, inline or not, and every load from the network: images only as
   ``data:`` URIs and styles only inline, which is how the pages are made (they open
   offline, from a USB stick or an e-mail attachment).
"""

from __future__ import annotations

import html as _html
import re

import nh3

#: The pages' Content-Security-Policy: no script at all, nothing from the network.
CSP_POLICY = ("default-src 'none'; script-src 'none'; object-src 'none'; frame-src 'none'; "
              "img-src data:; style-src 'unsafe-inline'; font-src data:; base-uri 'none'; "
              "form-action 'none'")
CSP = f'<meta http-equiv="Content-Security-Policy" content="{CSP_POLICY}">'

#: Markdown punctuation that makes emphasis, code, links, images, tables or strike-through
#: anywhere in a line (``( ) + - . #`` do so only at its start, handled apart).
_MD_SPECIAL = re.compile(r"([\\`*_{}\[\]!|~])")
_MD_LINE_START = re.compile(r"^(\s*)([#+\-=]|\d+(?=[.)]))")


def esc(text) -> str:
    """Text (any value, as ``str``) for HTML: ``& < > " '`` as entities."""
    return _html.escape(str(text), quote=True)


def md(text) -> str:
    """Text (any value, as ``str``) for Markdown: HTML special characters as entities and
    Markdown punctuation backslash-escaped, on one line, so the text is shown as it is and
    makes no tag, link, emphasis, list or code span."""
    s = _MD_SPECIAL.sub(r"\\\1", esc(" ".join(str(text).split())))
    # no heading or list either: "\\#", "\\-", "1\\." (a digit takes no backslash)
    return _MD_LINE_START.sub(lambda m: m[1] + (m[2] + "\\" if m[2][0].isdigit() else
                                               "\\" + m[2]), s)


def code(text) -> str:
    """Text shown as code in Markdown or HTML (``<code>``, escaped): a backtick in the
    text cannot end the code span."""
    return f"<code>{esc(text)}</code>"


def warnings_html(warnings, none: str = "None.") -> str:
    """A list of warnings (escaped) as HTML, or ``none``: what a page shows under
    "Warnings"."""
    items = [w for w in warnings if str(w).strip()]
    if not items:
        return f"<p>{esc(none)}</p>"
    return "<ul>" + "".join(f"<li><strong>warning:</strong> {esc(w)}</li>" for w in items) \
        + "</ul>"


# ----------------------------------------------------------------------------- sanitiser
_TAGS = (set(nh3.ALLOWED_TAGS) | {"style", "img", "table", "thead", "tbody", "tfoot", "tr",
                                  "th", "td", "caption", "section", "main", "span", "div"})
_CLEAN_CONTENT = {"script", "title", "iframe", "object", "embed", "noscript", "template",
                  "textarea", "xmp", "noembed", "noframes", "svg", "math", "applet",
                  "frameset", "frame", "select", "option", "button"}
_ATTRIBUTES = {"*": {"class", "id", "style", "title", "lang", "dir", "align", "valign",
                     "width", "height", "colspan", "rowspan", "alt", "type", "border",
                     "start", "scope", "headers"},
               "img": {"src"}, "a": {"href", "name"}}
_IMAGE_URI = ("data:image/png;base64,", "data:image/jpeg;base64,", "data:image/gif;base64,",
              "data:image/webp;base64,")


def _url_filter(tag: str, attr: str, value: str) -> str | None:
    """Links: relative, ``#``, http(s) or mailto; ``data:`` only as an image's source."""
    if attr in ("src", "href"):
        v = value.strip().lower()
        if attr == "src":
            return value if tag == "img" and v.startswith(_IMAGE_URI) else None
        if v.startswith("data:"):
            return None
    return value


def sanitise(fragment: str) -> str:
    """An HTML fragment with only the allowed tags and attributes left (nh3: ammonia's
    allow-list over the parsed tree; scripts, event handlers, ``javascript:`` and other
    script URLs, frames, objects and forms removed, with their content where it could
    run)."""
    return nh3.clean(fragment, tags=_TAGS, clean_content_tags=_CLEAN_CONTENT,
                     attributes=_ATTRIBUTES, url_schemes={"http", "https", "mailto", "data"},
                     attribute_filter=_url_filter, link_rel=None, strip_comments=True)


_TITLE = re.compile(r"<title[^>]*>(.*?)</title>", re.I | re.S)
_BODY_ATTRS = ('class="jp-Notebook"', 'data-jp-theme-light="true"',
               'data-jp-theme-name="JupyterLab Light"')


def sanitise_page(page: str, title: str | None = None) -> str:
    """A whole page rebuilt safe: our own ``<head>`` (charset, :data:`CSP`, the title as
    text) and the page's content through :func:`sanitise`. The page's own styles stay
    (inline ``<style>``, allowed by the policy); nothing it loads from the network does."""
    if title is None:
        m = _TITLE.search(page)
        title = _html.unescape(re.sub(r"<[^>]*>", "", m.group(1))).strip() if m else ""
    body_tag = re.search(r"<body([^>]*)>", page, re.I)
    attrs = " ".join(a for a in _BODY_ATTRS if body_tag and a in body_tag.group(1))
    return ('<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">\n' + CSP + "\n"
            '<meta name="viewport" content="width=device-width, initial-scale=1.0">\n'
            f"<title>{esc(title)}</title></head>\n<body{' ' + attrs if attrs else ''}>\n"
            + sanitise(page) + "\n</body></html>\n")
