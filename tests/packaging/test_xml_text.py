"""platoonctl.xml_text.quoteattr gives exactly xml.sax.saxutils.quoteattr's output."""

from __future__ import annotations

from xml.sax.saxutils import quoteattr as stdlib_quoteattr

import pytest
from hypothesis import given
from hypothesis import strategies as st

from platoonctl.xml_text import quoteattr


@pytest.mark.parametrize("text", ["", "cav", "a&b", "<x>", 'say "hi"', "it's", "'\"both\"'",
                                  "tab\there", "line\nbreak\r", "&amp;", "ä ü 車"])
def test_table(text: str) -> None:
    assert quoteattr(text) == stdlib_quoteattr(text)


@given(st.text(alphabet=st.sampled_from(list("ab&<>\"'\n\r\t ;#")) | st.characters()))
def test_any_text(text: str) -> None:
    assert quoteattr(text) == stdlib_quoteattr(text)
