"""The documentation stays short where it must, linked, and true to the command line."""
import argparse
import re

from conftest import ROOT

from train_rough_ros.app.cli import build_parser

README = ROOT / 'README.md'
INTERFACES = ROOT / 'docs' / 'interfaces.md'
MAX_README_LINES = 150
# Relative links of Markdown: [text](target) with no scheme; the anchor is dropped.
LINK = re.compile(r'\]\(([^)#:\s]+)(?:#[^)]*)?\)')


def _subcommands():
    """Names of the subcommands the ``train-rough`` parser has now."""
    parser = build_parser()
    actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    assert len(actions) == 1
    return sorted(actions[0].choices)


def _local_links(path):
    return [path.parent / target for target in LINK.findall(path.read_text(encoding='utf-8'))]


def test_readme_is_short():
    lines = README.read_text(encoding='utf-8').splitlines()
    assert len(lines) <= MAX_README_LINES, f'README.md has {len(lines)} lines'


def test_readme_links_exist():
    links = _local_links(README)
    assert any(p.name == 'interfaces.md' for p in links)
    missing = [str(p.relative_to(ROOT)) for p in links if not p.exists()]
    assert not missing, f'README.md links to missing files: {missing}'


def test_docs_links_exist():
    missing = [f'{doc.name} -> {p}' for doc in sorted((ROOT / 'docs').glob('*.md'))
               for p in _local_links(doc) if not p.exists()]
    assert not missing, f'broken links in docs/: {missing}'


def test_interfaces_document_every_subcommand():
    """Each subcommand of the parser has its entry (``**`train-rough CMD``) in the contract."""
    text = INTERFACES.read_text(encoding='utf-8')
    names = _subcommands()
    assert {'model', 'simulate', 'process', 'replay'} <= set(names)
    undocumented = [n for n in names if f'**`train-rough {n}' not in text]
    assert not undocumented, f'docs/interfaces.md lacks the subcommands {undocumented}'


def test_readme_lists_every_subcommand():
    text = README.read_text(encoding='utf-8')
    missing = [n for n in _subcommands() if f'`train-rough {n}' not in text]
    assert not missing, f'README.md command table lacks {missing}'
