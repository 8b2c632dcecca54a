"""The README's topic table is the registry's, and the README shows the two commands."""
import pathlib

from nnod_msgs_py.topics import markdown_table

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def test_readme_topic_table_matches_the_registry():
    text = README.read_text()
    table = text.split("<!-- topics:begin -->\n", 1)[1].split("<!-- topics:end -->", 1)[0]
    assert table.strip() == markdown_table().strip(), "regenerate the README table from nnod_msgs_py.topics"


def test_readme_shows_the_quick_start_commands():
    text = README.read_text()
    assert "make demo" in text and "make test" in text
