"""XML attribute quoting without ``xml.sax.saxutils``: that module imports ``urllib.request``
(http.client, email: ~60 ms of every ``platoonctl run``'s start-up) for functions we never
call.  ``quoteattr`` here gives exactly the standard library's output (tested)."""

from __future__ import annotations

#: what ``xml.sax.saxutils.quoteattr`` escapes, in its order (``&`` first)
_ESCAPES = (("&", "&amp;"), (">", "&gt;"), ("<", "&lt;"),
            ("\n", "&#10;"), ("\r", "&#13;"), ("\t", "&#9;"))


def quoteattr(data: str) -> str:
    """``data`` escaped and quoted as an XML attribute value (``xml.sax.saxutils.quoteattr``
    without extra entities)."""
    for raw, ent in _ESCAPES:
        data = data.replace(raw, ent)
    if '"' in data:
        if "'" in data:
            return '"{}"'.format(data.replace('"', "&quot;"))
        return f"'{data}'"
    return f'"{data}"'
