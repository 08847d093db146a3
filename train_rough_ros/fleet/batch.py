"""``train-rough batch``: many bags processed in parallel on Dask into a store (issue #14, item 1).

One bag is one task (:func:`run_job`): :func:`~train_rough_ros.app.process.process_bag` into
a scratch folder, then its tables into the :class:`~train_rough_ros.fleet.store.Store`. The
workers write the store themselves (a long run's bins are too big to send back), so with an
existing cluster (``--scheduler``) the bags, the vehicle and parameter files and the store
must be at the same paths on every worker (a shared file system), and the workers must run
this project's environment.

A bag that fails is stored as a ``runs`` row with status ``failed`` and its one-line error;
the others go on. A bag whose content hash (:func:`~train_rough_ros.fleet.store.content_hash`)
the store holds with status ok is skipped, so an interrupted batch resumes where it stopped.

The bag list (``--from LIST``) is a CSV file with a header or a YAML file; columns/keys:
``bag`` (required), ``vehicle``, ``params``, ``line``, ``direction`` (``increasing`` or
``decreasing``: the chainage's sense of travel), ``start_chainage_m``. Empty or absent ones take
the command line's. Relative paths are relative to the list's folder. The YAML form::

    defaults: {vehicle: config/vehicles/manchester_coach.yaml, line: north}
    bags:
      - {bag: runs/2025-01-07_am, direction: increasing}
      - {bag: runs/2025-01-07_pm, direction: decreasing, start_chainage_m: 1250.0}
"""
import csv
from dataclasses import dataclass, replace
from datetime import datetime, timezone
import os
from pathlib import Path
import shutil
import tempfile
import time
from typing import Callable, Dict, List, Optional, Sequence

from .store import content_hash, params_json, run_id_for, run_tables, RunRecord, safe_name, \
    Store, to_line_frame
from ..errors import UserError

LIST_KEYS = ('bag', 'vehicle', 'params', 'line', 'direction', 'start_chainage_m')
DIRECTIONS = ('increasing', 'decreasing')
DEFAULT_LINE = 'default'


@dataclass(frozen=True)
class Job:
    """One bag to process and how (paths as the workers see them)."""

    bag: str
    vehicle: str
    params: Optional[str] = None
    line: str = DEFAULT_LINE
    direction: str = 'increasing'
    start_chainage_m: Optional[float] = None
    content_hash: Optional[str] = None
    run_id: str = ''
    hash_error: Optional[str] = None       # the bag could not be read to hash it


@dataclass
class Outcome:
    """What became of one job: ``ok``, ``failed`` or ``skipped``."""

    job: Job
    status: str
    error: str = ''
    seconds: float = 0.0
    run_id: str = ''


def prepared(job: Job) -> Job:
    """Return the job with its content hash and run id (a bag not readable: hash_error set)."""
    try:
        digest = content_hash(job.bag)
    except (UserError, OSError) as exc:
        return replace(job, run_id=run_id_for(job.bag, None), hash_error=_one_line(exc))
    return replace(job, content_hash=digest, run_id=run_id_for(job.bag, digest))


def _one_line(exc: BaseException) -> str:
    """Describe a failure in one line: a UserError's text, else the type and first line."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ''
    return text if isinstance(exc, UserError) else f'{type(exc).__name__}: {text}'


def check_job(job: Job, where: str) -> None:
    """Fail now, with one line naming the list row, for a job's bad vehicle or parameters."""
    from ..app.cli import _load_run_params
    from ..model.vehicle import load_vehicle
    safe_name(job.line, f'{where}: line')
    if job.direction not in DIRECTIONS:
        raise UserError(f'{where}: direction {job.direction!r}: expected one of '
                        f'{", ".join(DIRECTIONS)}')
    try:
        load_vehicle(job.vehicle)
        _load_run_params(job.params)
    except UserError as exc:
        raise UserError(f'{where}: {exc}') from None


def run_job(job: Job, store_path: str) -> Dict:
    """Process one bag and store it (a Dask task); returns status, error, seconds."""
    start = time.perf_counter()
    store = Store(store_path)
    scratch = Path(tempfile.mkdtemp(prefix='train-rough-batch-'))
    values = {'bag': job.bag, 'content_hash': job.content_hash, 'vehicle_file': job.vehicle,
              'direction': job.direction, 'start_chainage_m': job.start_chainage_m,
              'project_version': _version(), 'status': 'failed'}
    tables = {}
    try:
        if job.hash_error:
            raise UserError(job.hash_error)
        summary, out_dir = _process(job, scratch)
        values.update(_summary_values(summary, job.bag))
        tables = run_tables(out_dir)
        if job.direction == 'decreasing':
            params = summary.get('params') or {}
            tables = to_line_frame(tables, params.get('start_chainage_m') or 0.0,
                                   params.get('section_m') or 100.0)
        values.update(status='ok', error='')
    except Exception as exc:  # noqa: BLE001 - every failure of a bag is that bag's, one line
        values['error'] = _one_line(exc)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    values['processed_at'] = datetime.now(timezone.utc)
    values['processing_s'] = round(time.perf_counter() - start, 3)
    store.write_run(RunRecord(job.run_id, job.line, values), tables)
    return {'status': values['status'], 'error': values['error'],
            'seconds': values['processing_s']}


def _process(job: Job, scratch: Path):
    """process_bag on the job's bag into ``scratch/run`` (no figures): summary, folder."""
    from ..app.cli import _load_run_params
    from ..app.process import process_bag
    from ..estimation.params import params_from_dict
    from ..model.vehicle import load_vehicle
    params, detector = _load_run_params(job.params)
    if job.start_chainage_m is not None:
        params = params_from_dict({'start_chainage_m': job.start_chainage_m},
                                  'start_chainage_m', base=params)
    out_dir = scratch / 'run'
    summary = process_bag(job.bag, load_vehicle(job.vehicle), out_dir, params, figure=False,
                          detector_params=detector)
    return summary, out_dir


def _summary_values(summary: Dict, bag: str) -> Dict:
    """Return the ``runs`` columns that come from the run's summary.json and the bag."""
    from ..io.mcap_stream import BagStream
    start_ns = BagStream(bag, imu_topics=None).start_ns
    scale = summary.get('odometry_scale') or {}
    return {'vehicle': summary.get('vehicle'),
            'date': datetime.fromtimestamp(start_ns * 1e-9, timezone.utc),
            'start_chainage_m': (summary.get('params') or {}).get('start_chainage_m'),
            # summary.json has no mean speed yet: null until it has (issue #14).
            'mean_speed_mps': summary.get('mean_speed_mps'),
            'max_speed_mps': summary.get('max_speed_mps'),
            'duration_s': summary.get('duration_s'),
            'odometry_scale_error': summary.get('odometry_scale_error'),
            'odometry_scale_status': scale.get('status'),
            'params_json': params_json(summary)}


def _version() -> str:
    from .. import __version__
    return __version__


def read_list(path, defaults: Job) -> List[Job]:
    """Read the jobs of a bag list (CSV with a header, or YAML ``bags:``), defaults filled."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f'{path}: bag list not found')
    if path.suffix.lower() in ('.yaml', '.yml'):
        rows, defaults = _yaml_rows(path, defaults)
    else:
        with open(path, newline='', encoding='utf-8') as stream:
            reader = csv.DictReader(stream)
            unknown = [k for k in reader.fieldnames or () if k not in LIST_KEYS]
            if unknown or 'bag' not in (reader.fieldnames or ()):
                raise UserError(f'{path}: line 1: column {(unknown or ["bag"])[0]!r}: the '
                                f'columns are {", ".join(LIST_KEYS)} (bag required)')
            rows = [(f'{path}: line {n}', row) for n, row in enumerate(reader, start=2)]
    return [_job(row, where, defaults, path.parent) for where, row in rows]


def _yaml_rows(path: Path, defaults: Job):
    from ..io.yamlio import load_yaml
    data = load_yaml(path)
    bags = data.get('bags')
    if not isinstance(bags, list) or set(data) - {'bags', 'defaults'}:
        raise UserError(f'{path}: expected bags: (a list) and optionally defaults:')
    if data.get('defaults'):
        defaults = _job(data['defaults'], f'{path}: defaults', defaults, path.parent,
                        need_bag=False)
    rows = [(f'{path}: bags[{n}]', row) for n, row in enumerate(bags)]
    return rows, defaults


def _job(row, where: str, defaults: Job, base: Path, need_bag: bool = True) -> Job:
    """One list row as a job: empty values take ``defaults``', paths relative to ``base``."""
    if not isinstance(row, dict):
        raise UserError(f'{where}: expected a mapping with {", ".join(LIST_KEYS)}')
    unknown = [k for k in row if k not in LIST_KEYS]
    if unknown:
        raise UserError(f'{where}: {unknown[0]!r}: unknown (use {", ".join(LIST_KEYS)})')
    given = {k: str(v).strip() for k, v in row.items() if v is not None and str(v).strip()}
    if need_bag and 'bag' not in given:
        raise UserError(f'{where}: no bag')
    for key in ('bag', 'vehicle', 'params'):
        if key in given:
            given[key] = os.path.abspath(base / given[key])
    if 'start_chainage_m' in given:
        try:
            given['start_chainage_m'] = float(given['start_chainage_m'])
        except ValueError:
            raise UserError(f"{where}: start_chainage_m {given['start_chainage_m']!r}: "
                            'not a number') from None
    return replace(defaults, **given)


def plan(jobs: Sequence[Job], store: Store) -> List[Outcome]:
    """Hash the bags; the ones already stored ok (or twice in the list) come back skipped.

    Paths are made absolute: the workers may run elsewhere (the same shared paths).
    """
    done = store.ok_hashes()
    seen: Dict[str, str] = {}
    outcomes = []
    absolute = [replace(j, bag=os.path.abspath(j.bag), vehicle=os.path.abspath(j.vehicle),
                        params=j.params and os.path.abspath(j.params)) for j in jobs]
    for job in map(prepared, absolute):
        if job.content_hash in done:
            outcomes.append(Outcome(job, 'skipped', f'already stored as {done[job.content_hash]}',
                                    run_id=done[job.content_hash]))
        elif job.content_hash in seen:
            outcomes.append(Outcome(job, 'skipped', f'same recording as {seen[job.content_hash]}',
                                    run_id=job.run_id))
        else:
            if job.content_hash:
                seen[job.content_hash] = job.bag
            outcomes.append(Outcome(job, 'todo', run_id=job.run_id))
    return outcomes


def run_batch(jobs: Sequence[Job], store_path, workers: int = 2,
              scheduler: Optional[str] = None, processes: bool = True,
              progress: Optional[Callable[[float], None]] = None,
              report: Optional[Callable[[Outcome], None]] = None, align: bool = True,
              on_aligned: Optional[Callable[[str, Dict], None]] = None) -> List[Outcome]:
    """Process ``jobs`` on Dask into the store; returns one outcome per job, in order.

    A ``LocalCluster`` of ``workers`` single-threaded workers (``processes=False``: threads
    of this process, quicker to start, for small batches), or the cluster at ``scheduler``.
    ``report`` is called with each outcome as it is known (skipped ones first). Then, with
    ``align``, every line the jobs are on is aligned to its reference
    (:func:`~train_rough_ros.fleet.align.align_line`, the first run by date) and
    ``on_aligned(line, results)`` called with each line's alignments.
    """
    store = Store(store_path)
    store.path.mkdir(parents=True, exist_ok=True)
    store.clean_orphans()
    outcomes = plan(jobs, store)
    todo = [o for o in outcomes if o.status == 'todo']
    for outcome in outcomes:
        if outcome.status == 'skipped' and report:
            report(outcome)
    if todo:
        with _Client(workers, scheduler, processes) as client:
            _run_on(client, todo, str(store.path.resolve()), progress, report)
    elif progress:
        progress(1.0)
    if align:
        from .align import align_line
        lines = {r['line'] for r in store.runs() if r['status'] == 'ok'}
        for line in sorted(lines & {o.job.line for o in outcomes}):
            results = align_line(store.path, line)
            if on_aligned:
                on_aligned(line, results)
    return outcomes


def _run_on(client, todo: List[Outcome], store_path: str, progress, report) -> None:
    from distributed import as_completed
    futures = {client.submit(run_job, o.job, store_path, key=f'bag-{o.job.run_id}',
                             pure=False): o for o in todo}
    for count, future in enumerate(as_completed(futures), start=1):
        outcome = futures[future]
        try:
            result = future.result()
        except Exception as exc:  # noqa: BLE001 - a worker lost mid-task: that bag failed
            result = {'status': 'failed', 'error': f'worker lost: {_one_line(exc)}',
                      'seconds': 0.0}
            _store_lost(outcome.job, store_path, result['error'])
        outcome.status, outcome.error = result['status'], result['error']
        outcome.seconds = result['seconds']
        if progress:
            progress(count / len(todo))
        if report:
            report(outcome)


def _store_lost(job: Job, store_path: str, error: str) -> None:
    values = {'bag': job.bag, 'content_hash': job.content_hash, 'vehicle_file': job.vehicle,
              'direction': job.direction, 'status': 'failed', 'error': error,
              'project_version': _version(), 'processed_at': datetime.now(timezone.utc)}
    Store(store_path).write_run(RunRecord(job.run_id, job.line, values), {})


class _Client:
    """A Dask client on a new LocalCluster or the scheduler at ``address``; closes both."""

    def __init__(self, workers: int, address: Optional[str], processes: bool):
        self.workers, self.address, self.processes = workers, address, processes
        self.cluster = self.client = None

    def __enter__(self):
        from distributed import Client, LocalCluster
        if self.address:
            try:
                self.client = Client(self.address, timeout='15s')
            except (OSError, TimeoutError) as exc:
                raise UserError(f'--scheduler {self.address}: cannot connect '
                                f'({_one_line(exc)})') from None
            return self.client
        if self.workers < 1:
            raise UserError(f'--workers: must be >= 1, got {self.workers}')
        self.cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1,
                                    processes=self.processes, dashboard_address=None)
        self.client = Client(self.cluster)
        return self.client

    def __exit__(self, *exc) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def format_outcome(outcome: Outcome) -> str:
    """One line per bag: ``ok``/``failed``/``skipped``, the run id or the error."""
    job = outcome.job
    if outcome.status == 'ok':
        return f'ok       {job.bag} -> {outcome.run_id} ({outcome.seconds:.1f} s)'
    if outcome.status == 'skipped':
        return f'skipped  {job.bag}: {outcome.error}'
    # A UserError names the bag already.
    error = outcome.error if outcome.error.startswith(job.bag) else f'{job.bag}: {outcome.error}'
    return f'failed   {error}'


def print_outcome(outcome: Outcome) -> None:
    """Print :func:`format_outcome` (stdout, flushed: the progress bar is on stderr)."""
    print(format_outcome(outcome), flush=True)
