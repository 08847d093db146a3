"""Benchmark: the whole ``train-rough process`` command from the shell, 6 s to 60 min of data.

Usage: python scripts/bench_long.py [--runs 3] [--runs-hour 1] [--cache /tmp/h6] [--regenerate]
       [--memory-limit-gb 8] [--skip-hour | --force-hour] [--src DIR] [--importtime] [--json F]

Times the command a user types, ``train-rough process BAG --vehicle
config/vehicles/manchester_coach.yaml --out OUT --quiet``, as a child process: wall time from
the shell (imports, model, filter, detection, outputs, figures, report, exit) and the child's
peak resident memory (``/usr/bin/time -v``; else ``getrusage(RUSAGE_CHILDREN)`` in a fresh
wrapper process per run), on three recordings of the 8-sensor, 1 kHz Manchester coach:

* ``bags/default_short``: the committed 6 s bag (with ``truth/``): the fixed cost;
* ``loop_5min``: one 5-minute lap of a 6 km loop, simulated by ``train-rough simulate``;
* ``loop_60min``: that lap twelve times, **a train going round a 6 km loop twelve times**
  (continuous stamps and odometry), in four 15-minute ``.mcap`` files with zstd chunks, as
  ``ros2 bag record -s mcap --max-bag-duration 900`` writes them.

Both loop bags are made by ``scripts/make_long_bag.py`` and cached (``--cache``, reused unless
``--regenerate``). The hour runs under ``prlimit --as`` (``--memory-limit-gb``) and only when
the 6 s and 5-minute runs, extrapolated linearly in duration, say it fits in that limit and in
the free memory (``--force-hour`` runs it anyway, ``--skip-hour`` never). Prints a table with the
targets of issue #11 (peak RSS <= 1 GB and within 25 % of the 5-minute run's, >= 100x real
time, fixed cost <= 2.5 s) and the ``stages_s`` of each run's ``summary.json``.
``--importtime`` adds the import cost of the 6 s run per top-level package (``-X importtime``).
"""
import argparse
import json
import os
from pathlib import Path
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'scripts'))
from make_long_bag import DEFAULT_CACHE, long_bag  # noqa: E402 - the sibling script

VEHICLE = ROOT / 'config' / 'vehicles' / 'manchester_coach.yaml'
GNU_TIME = Path('/usr/bin/time')
TARGET_RSS_MB = 1024.0
TARGET_RSS_RATIO = 1.25
TARGET_REALTIME = 100.0
TARGET_FIXED_S = 2.5
MARGIN_MB = 2048.0              # left free for the others on the machine
_RUSAGE_WRAPPER = ('import resource, subprocess, sys; rc = subprocess.call(sys.argv[2:]); '
                   'u = resource.getrusage(resource.RUSAGE_CHILDREN); '
                   'open(sys.argv[1], "w").write(f"{u.ru_maxrss} {u.ru_utime + u.ru_stime}"); '
                   'sys.exit(rc)')


def _command(src: Path) -> list:
    """Return ``train-rough`` as the user has it: the console script beside this Python."""
    script = Path(sys.executable).with_name('train-rough')
    if src == ROOT and script.is_file():
        return [str(script)]
    return [sys.executable, '-m', 'train_rough_ros.app.cli']


def _environment(src: Path) -> dict:
    env = dict(os.environ)
    if src != ROOT:                         # run another checkout (e.g. a git archive)
        env['PYTHONPATH'] = os.pathsep.join([str(src), env.get('PYTHONPATH', '')])
    return env


def _has_quiet(src: Path) -> bool:
    helptext = subprocess.run(_command(src) + ['process', '--help'], capture_output=True,
                              text=True, env=_environment(src), cwd=src).stdout
    return '--quiet' in helptext


def _measured(argv: list, env: dict, cwd: Path, limit_mb: float):
    """Run ``argv``; return (wall s, peak RSS MB, CPU s, exit status, stderr tail)."""
    with tempfile.TemporaryDirectory(prefix='bench_long_') as tmp:
        report = Path(tmp) / 'rusage'
        if GNU_TIME.is_file():
            wrapped = [str(GNU_TIME), '-v', '-o', str(report)] + argv
        else:
            wrapped = [sys.executable, '-c', _RUSAGE_WRAPPER, str(report)] + argv
        if limit_mb and shutil.which('prlimit'):
            wrapped = ['prlimit', f'--as={int(limit_mb * 2 ** 20)}'] + wrapped
        t0 = time.perf_counter()
        done = subprocess.run(wrapped, env=env, cwd=cwd, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True)
        wall_s = time.perf_counter() - t0
        text = report.read_text() if report.is_file() else ''
    if GNU_TIME.is_file():
        fields = dict(line.strip().rsplit(': ', 1) for line in text.splitlines()
                      if ': ' in line)
        rss_kb = float(fields.get('Maximum resident set size (kbytes)', 'nan'))
        cpu_s = (float(fields.get('User time (seconds)', 'nan'))
                 + float(fields.get('System time (seconds)', 'nan')))
    else:
        rss_kb, cpu_s = (float(x) for x in text.split()) if text.strip() else (float('nan'),) * 2
    return wall_s, rss_kb / 1024.0, cpu_s, done.returncode, done.stderr.strip().splitlines()[-3:]


def bench(name: str, bag: Path, runs: int, args) -> dict:
    """Run ``process`` on ``bag`` ``runs`` times; return walls, RSS and the last summary."""
    out = args.cache / 'out' / name
    argv = _command(args.src) + ['process', str(bag), '--vehicle', str(VEHICLE), '--out',
                                 str(out)] + (['--quiet'] if args.quiet else [])
    result = {'name': name, 'bag': str(bag), 'files': len(list(Path(bag).glob('*.mcap'))),
              'wall_s': [], 'cpu_s': [], 'rss_mb': [], 'command': ' '.join(argv)}
    for i in range(runs):
        wall_s, rss_mb, cpu_s, status, tail = _measured(
            argv, _environment(args.src), args.src, args.memory_limit_gb * 1024)
        print(f'  {name} run {i + 1}/{runs}: {wall_s:.2f} s wall, {cpu_s:.2f} s CPU, '
              f'{rss_mb:.0f} MB, exit {status} (load {os.getloadavg()[0]:.1f})', flush=True)
        if status != 0:
            limit = f' under prlimit --as={args.memory_limit_gb:g} GB' if \
                args.memory_limit_gb else ''
            result['failed'] = f"exit {status}{limit}: {tail[-1] if tail else ''}".strip()
            return result
        result['wall_s'].append(wall_s)
        result['rss_mb'].append(rss_mb)
        result['cpu_s'].append(cpu_s)
    summary = json.loads((out / 'summary.json').read_text())
    result['summary'] = {k: summary.get(k) for k in (
        'duration_s', 'processing_s', 'startup_s', 'total_s', 'realtime_factor',
        'stages_s', 'defects_found', 'warnings')}
    result['duration_s'] = summary['duration_s']
    return result


def hour_verdict(short: dict, five: dict, limit_mb: float) -> tuple:
    """Extrapolate the hour's peak RSS from the 6 s and 5-minute runs; say whether to run it.

    Linear in duration, rss(T) = rss(6 s) + (rss(5 min) - rss(6 s)) (T - 6) / (300 - 6): an
    upper bound for a pipeline that streams, the expected cost for one that reads it all.
    """
    if 'failed' in short or 'failed' in five:
        return None, False, 'a shorter run failed'
    r6, r5 = max(short['rss_mb']), max(five['rss_mb'])
    d6, d5 = short['duration_s'], five['duration_s']
    predicted = r6 + (r5 - r6) * (3600.0 - d6) / (d5 - d6)
    available = _available_mb()
    budget = min(limit_mb, available - MARGIN_MB)
    why = (f'extrapolated peak RSS {predicted / 1024:.1f} GB (linear in duration) against a '
           f'budget of {budget / 1024:.1f} GB (limit {limit_mb / 1024:.0f} GB, '
           f'{available / 1024:.1f} GB available)')
    return predicted, predicted <= budget, why


def _available_mb() -> float:
    for line in Path('/proc/meminfo').read_text().splitlines():
        if line.startswith('MemAvailable:'):
            return float(line.split()[1]) / 1024.0
    return float('nan')


def _row(r: dict) -> str:
    if 'failed' in r or not r['wall_s']:
        return f"{r['name']:<14} failed: {r.get('failed', 'not run')}"
    best, median = min(r['wall_s']), statistics.median(r['wall_s'])
    return (f"{r['name']:<14} {r['duration_s']:>8.1f} {r['files']:>5} {len(r['wall_s']):>4} "
            f"{best:>8.2f} {median:>8.2f} {min(r['cpu_s']):>8.2f} "
            f"{r['duration_s'] / best:>8.1f} {max(r['rss_mb']):>8.0f}")


def _check(label: str, value, target: str, ok) -> str:
    mark = 'n/a ' if ok is None else ('PASS' if ok else 'FAIL')
    return f'  [{mark}] {label:<34} {value:<22} target {target}'


def print_report(results: dict, hour_note: str) -> None:
    """Print the table, the targets beside the numbers and each run's stages."""
    print('\nrecording      data [s] files runs wall best   median CPU best   x real  peak RSS')
    print('                                          [s]      [s]      [s]     time      [MB]')
    for r in results.values():
        print(_row(r))
    names = ('default_short', 'loop_5min', 'loop_60min')
    short, five, hour = (results.get(k, {}) for k in names)
    print('\ntargets (issue #11):')
    fixed = min(short['wall_s']) if short.get('wall_s') else None
    print(_check('fixed cost (6 s bag, best wall)', f'{fixed:.2f} s' if fixed else '-',
                 f'<= {TARGET_FIXED_S} s', fixed <= TARGET_FIXED_S if fixed else None))
    ran = bool(hour.get('wall_s'))
    rss = max(hour['rss_mb']) if ran else None
    print(_check('hour peak RSS', f'{rss:.0f} MB' if ran else '-', f'<= {TARGET_RSS_MB:.0f} MB',
                 rss <= TARGET_RSS_MB if ran else None))
    ratio = rss / max(five['rss_mb']) if ran and five.get('rss_mb') else None
    print(_check('hour RSS / 5-minute RSS', f'{ratio:.2f}' if ratio else '-',
                 f'<= {TARGET_RSS_RATIO}', ratio <= TARGET_RSS_RATIO if ratio else None))
    factor = hour['duration_s'] / min(hour['wall_s']) if ran else None
    print(_check('hour real-time factor (shell)', f'{factor:.0f}x' if ran else '-',
                 f'>= {TARGET_REALTIME:.0f}x', factor >= TARGET_REALTIME if ran else None))
    if five.get('wall_s'):
        factor5 = five['duration_s'] / min(five['wall_s'])
        print(f'  (5-minute real-time factor from the shell: {factor5:.0f}x)')
    if hour_note:
        print(f'  hour: {hour_note}')
    print('\nstages of the last run (summary.json stages_s; s):')
    for r in results.values():
        if 'summary' in r:
            print(f"  {r['name']:<14} {_stages(r)}")


def _stages(r: dict) -> str:
    s = r['summary']
    parts = [f'{k} {v:.2f}' for k, v in (s.get('stages_s') or {}).items()]
    total, processing = s.get('total_s') or 0.0, s.get('processing_s') or 0.0
    parts.append(f'sections+figures+report {total - processing:.2f}')
    parts.append(f"startup {s.get('startup_s') or 0.0:.2f}")
    outside = r['wall_s'][-1] - total - (s.get('startup_s') or 0.0)
    parts.append(f'outside process_bag (imports, vehicle, exit) {outside:.2f}')
    return ', '.join(parts)


def import_times(args, top: int = 15) -> tuple:
    """Return the slowest top-level packages of one 6 s run: [(package, own s, first by)], total.

    Self times of ``-X importtime`` summed per top-level package: they do not overlap, so they
    add up to the whole import cost. ``first by`` is the module whose import first pulled the
    package in (``top level``: the command module itself, or a function importing lazily).
    """
    out = args.cache / 'out' / 'importtime'
    argv = [sys.executable, '-X', 'importtime', '-m', 'train_rough_ros.app.cli', 'process',
            str(ROOT / 'bags' / 'default_short'), '--vehicle', str(VEHICLE), '--out', str(out)]
    argv += ['--quiet'] if args.quiet else []
    lines = subprocess.run(argv, capture_output=True, text=True, env=_environment(args.src),
                           cwd=args.src, check=True).stderr.splitlines()
    own, first = {}, {}
    for module, self_s, ancestors in _import_tree(lines):
        root = module.split('.')[0]
        own[root] = own.get(root, 0.0) + self_s
        if root not in first:
            outer = [m for m in ancestors if m.split('.')[0] != root]
            first[root] = outer[-1] if outer else 'top level'
    ranked = sorted(own.items(), key=lambda item: -item[1])
    return [(name, seconds, first[name]) for name, seconds in ranked[:top]], sum(own.values())


def _import_tree(lines):
    """Yield (module, self s, its importers outermost first) in the order imports began.

    ``-X importtime`` prints a module when its import ends, after its own imports, indented
    two spaces per level: rebuild the tree, then walk it depth first.
    """
    pending = {}                                        # depth -> finished, parent not yet
    for line in lines:
        if not line.startswith('import time:') or 'self [us]' in line:
            continue
        self_us, _, name = line[len('import time:'):].split('|')
        depth = (len(name) - len(name.lstrip())) // 2
        node = (name.strip(), float(self_us) * 1e-6, pending.pop(depth + 1, []))
        pending.setdefault(depth, []).append(node)
    todo = [(node, ()) for node in reversed(pending.get(0, []))]
    while todo:
        (module, self_s, children), ancestors = todo.pop()
        yield module, self_s, ancestors
        todo += [(child, ancestors + (module,)) for child in reversed(children)]


def _print_import_times(args) -> None:
    ranked, total = import_times(args)
    print(f'\nimports of one 6 s run: {total:.2f} s in all (-X importtime, own time per '
          'top-level package; first imported by)')
    for name, seconds, by in ranked:
        print(f'  {name:<20} {seconds:6.3f} s   {by}')


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=3,
                        help='runs of the 6 s and 5-minute bags (default 3)')
    parser.add_argument('--runs-hour', type=int, default=1, help='runs of the hour (default 1)')
    parser.add_argument('--cache', type=Path, default=DEFAULT_CACHE,
                        help=f'generated bags and outputs (default {DEFAULT_CACHE})')
    parser.add_argument('--regenerate', action='store_true', help='remake the cached bags')
    parser.add_argument('--memory-limit-gb', type=float, default=8.0,
                        help='address-space limit of each run (prlimit --as; 0: none)')
    hour = parser.add_mutually_exclusive_group()
    hour.add_argument('--skip-hour', action='store_true', help='do not run the hour')
    hour.add_argument('--force-hour', action='store_true',
                      help='run the hour even if the extrapolation says it will not fit')
    parser.add_argument('--src', type=Path, default=ROOT,
                        help='source tree to run (default: this checkout)')
    parser.add_argument('--importtime', action='store_true',
                        help='also list the slowest imports of the 6 s run')
    parser.add_argument('--json', type=Path, help='also write the results to this file')
    return parser


def main():
    """Make or find the bags, run the command on each, print the table."""
    args = _parser().parse_args()
    args.src = args.src.resolve()
    args.quiet = _has_quiet(args.src)
    print(f"command: train-rough process BAG --vehicle {VEHICLE.relative_to(ROOT)} --out OUT"
          f"{' --quiet' if args.quiet else ''}   (source {args.src}"
          f"{'' if args.quiet else '; process has no --quiet yet: run without it'})")
    print(f"peak RSS from {GNU_TIME if GNU_TIME.is_file() else 'getrusage(RUSAGE_CHILDREN)'}"
          f', each run under prlimit --as={args.memory_limit_gb:g} GB' if args.memory_limit_gb
          else '')
    bags = {'default_short': ROOT / 'bags' / 'default_short',
            'loop_5min': long_bag(args.cache, 1, args.regenerate, resimulate=args.regenerate)}
    if not args.skip_hour:
        bags['loop_60min'] = long_bag(args.cache, 12, args.regenerate)
    print('loop bags: a train going round a 6 km loop (one simulated 5-minute lap; the hour is '
          'that lap twelve times, continuous stamps and odometry)', flush=True)
    results = {}
    for name in ('default_short', 'loop_5min'):
        results[name] = bench(name, bags[name], args.runs, args)
    predicted, fits, why = hour_verdict(results['default_short'], results['loop_5min'],
                                        args.memory_limit_gb * 1024 or float('inf'))
    note = why
    if args.skip_hour or not (fits or args.force_hour):
        results['loop_60min'] = {'name': 'loop_60min', 'failed': f'not run: {why}'}
    else:
        results['loop_60min'] = bench('loop_60min', bags['loop_60min'], args.runs_hour, args)
    print_report(results, note)
    if args.importtime:
        _print_import_times(args)
    if args.json:
        args.json.write_text(json.dumps({'results': results, 'hour_extrapolated_rss_mb':
                                         predicted, 'hour_note': note}, indent=2))


if __name__ == '__main__':
    main()
