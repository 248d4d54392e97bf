"""Markdown tables for notebooks and reports (pandas is not a dependency)."""

__all__ = ["markdown_table", "md_table"]


def markdown_table(header, rows, digits: int = 4) -> str:
    """A Markdown table: ``header`` (column names) and ``rows`` (sequences of cells). Floats are
    printed with ``digits`` significant digits, None as "–", and a literal ``|`` in a cell is
    escaped (it would end the cell)."""
    def cell(v):
        if v is None:
            return "–"
        if isinstance(v, float):
            return f"{v:.{digits}g}"
        return str(v).replace("|", "\\|")
    lines = ["| " + " | ".join(str(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def md_table(header, rows, digits: int = 4):
    """:func:`markdown_table` as an ``IPython.display.Markdown`` object (for ``display`` in a
    notebook)."""
    from IPython.display import Markdown

    return Markdown(markdown_table(header, rows, digits))
