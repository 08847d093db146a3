"""The documentation stays short where it must, linked, and true to the command line."""
import argparse
import ast
from dataclasses import fields
import re

from conftest import ROOT

from train_rough_ros.app.cli import build_parser
from train_rough_ros.estimation.estimator import Counters

README = ROOT / 'README.md'
INTERFACES = ROOT / 'docs' / 'interfaces.md'
BAGS_README = ROOT / 'bags' / 'README.md'
APP = ROOT / 'train_rough_ros' / 'app'
# Dict literals of these are summary.json's (parts) ...
SUMMARY_DICTS = [APP / 'run_summary.py', APP / 'outputs.py',
                 ROOT / 'train_rough_ros' / 'evaluation' / 'run.py']
# ... and ``summary[KEY] = ...`` in these adds keys.
SUMMARY_WRITERS = SUMMARY_DICTS + [APP / 'process.py']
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


def _documents():
    return [README, BAGS_README] + sorted((ROOT / 'docs').glob('*.md'))


def test_docs_links_exist():
    missing = [f'{doc.name} -> {p}' for doc in _documents()[1:]
               for p in _local_links(doc) if not p.exists()]
    assert not missing, f'broken links in docs/ and bags/: {missing}'


def test_docs_point_only_inside_the_project_and_carry_no_open_checks():
    """No link to the briefing folder outside the project; no item left marked for checking."""
    found = [f'{doc.relative_to(ROOT)}:{n}: {line.strip()}' for doc in _documents()
             for n, line in enumerate(doc.read_text(encoding='utf-8').splitlines(), 1)
             if '../shared' in line or 'INTERFACES.md' in line or 'lead: check' in line]
    assert not found, '\n'.join(found)


def _summary_keys():
    """String keys the code writes into summary.json: dict literals and ``summary[...] =``."""
    keys = set()
    for path in SUMMARY_WRITERS:
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
            if isinstance(node, ast.Dict) and path in SUMMARY_DICTS:
                keys |= {k.value for k in node.keys if isinstance(k, ast.Constant)}
            elif isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Subscript):
                target = node.targets[0]
                if isinstance(target.value, ast.Name) and target.value.id == 'summary' and \
                        isinstance(target.slice, ast.Constant):
                    keys.add(target.slice.value)
    return keys


def test_interfaces_document_every_summary_key_and_counter():
    """Each key the code writes into summary.json (and each counter) is named in the contract."""
    text = INTERFACES.read_text(encoding='utf-8')
    section = text[text.index('**`summary.json`** keys'):text.index('## Model summary')]
    keys = _summary_keys() | {f.name for f in fields(Counters)}
    assert {'bag', 'stages_s', 'counters', 'warnings', 'recovered', 'accuracy'} <= keys
    undocumented = sorted(k for k in keys if f'`{k}`' not in section)
    assert not undocumented, f'docs/interfaces.md: summary.json keys not described: {undocumented}'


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
