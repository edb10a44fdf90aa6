"""Output: result folders written whole, atomic files, tables and figures."""
