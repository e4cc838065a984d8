"""Built-in criteria of invstat (import package ``invstat.criteria``).

Each module defines one criterion against invstat's public interface only and is registered in
``pyproject.toml`` under the entry-point group ``invstat.criteria``, exactly like a plug-in.
"""
