"""MkDocs hook: the repository files the manual links to, outside ``docs/``, go into the site.

A chapter links to ``../config/rx90tui.toml`` or shows ``../screenshots/….svg``: right when the
page is read in the repository, outside the site's tree for MkDocs. This hook adds those
folders' files to the site (``config/…``, ``screenshots/…``) and rewrites the links to them, so
that ``mkdocs build --strict`` checks them like every other link.
"""

from __future__ import annotations

import re
from pathlib import Path

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[1]
#: Repository folders the manual links into.
FOLDERS = ("config", "screenshots")
LINK = re.compile(r"\]\(\.\./(" + "|".join(FOLDERS) + r")/")


def on_files(files: Files, config) -> Files:
    for folder in FOLDERS:
        for path in sorted((ROOT / folder).iterdir()):
            if path.is_file() and not path.name.endswith(".py"):
                uri = f"{folder}/{path.name}"
                files.append(
                    File(uri, str(ROOT), config["site_dir"], config["use_directory_urls"])
                )
    return files


def on_page_markdown(markdown: str, page, config, files) -> str:
    return LINK.sub(r"](\1/", markdown)
