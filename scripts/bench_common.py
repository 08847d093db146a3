"""What the benchmark scripts share: the code state, the machine, the document's pieces."""
import datetime
import os
from pathlib import Path
import subprocess
import sys
import traceback
from typing import List, Sequence

ROOT = Path(__file__).resolve().parents[1]


def code_state() -> str:
    """Return the commit and whether the package had uncommitted changes (read-only git)."""
    def git(*args):
        return subprocess.run(['git', *args], cwd=ROOT, capture_output=True,
                              text=True).stdout.strip()
    try:
        head = git('rev-parse', '--short', 'HEAD')
        dirty = git('status', '--porcelain', '--', 'train_rough_ros').splitlines()
    except OSError:
        return 'an unknown commit'
    return f'{head or "?"}' + (f' with {len(dirty)} uncommitted file(s) in train_rough_ros/'
                               if dirty else '')


def machine() -> str:
    """Describe the machine: ``a machine with nproc = N (arch)``."""
    try:
        count = subprocess.run(['nproc'], capture_output=True, text=True).stdout.strip()
    except OSError:
        count = '?'
    return f'a machine with nproc = {count} ({os.uname().machine})'


def command_line(script: str, argv) -> str:
    """Return the command that reproduces a run: ``python scripts/SCRIPT ARGS``."""
    args = argv if argv is not None else sys.argv[1:]
    return f'python scripts/{script}' + ''.join(f' {a}' for a in args)


def document_head(title: str, command: str, code: str) -> List[str]:
    """Return a result file's first lines: title, the command that reproduces it, when, where."""
    return [f'# {title}', '', f'Reproduce: `{command}`', '',
            f'Measured {datetime.date.today().isoformat()} on {machine()}, code at {code}.', '']


def markdown_table(header: Sequence[str], rows: List[List[str]]) -> List[str]:
    """Return ``rows`` under ``header`` as markdown table lines."""
    lines = ['| ' + ' | '.join(header) + ' |', '|' + ' --- |' * len(header)]
    return lines + ['| ' + ' | '.join(row) + ' |' for row in rows]


def error_line(exc: Exception, folder: Path) -> str:
    """One line for a table; the traceback goes to ``folder/errors.log``."""
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / 'errors.log', 'a', encoding='utf-8') as stream:
        stream.write(traceback.format_exc() + '\n')
    return f'{type(exc).__name__}: {exc}'.splitlines()[0][:160]


def write_document(doc: Path, text: str) -> None:
    """Write the markdown result file (its folder made) and print it."""
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(text, encoding='utf-8')
    print(text)
