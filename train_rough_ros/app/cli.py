"""The ``train-rough`` command: model, simulate, process, replay, demo.

User mistakes (a missing file, a bad parameter, a bag that is not a bag) end in one line on
stderr, ``train-rough: error: ...``, and exit status 2; nothing is left behind as if complete.
"""
import argparse
import json
import os
import sys

from ..errors import UserError
from ..paths import default_vehicle_path

# The filter's matrices are 40 x 40 and its threads are ours: a pool of BLAS threads only
# competes with them (the filter stage took 2-3x as long under load). Set before numpy
# loads (nothing above imports it).
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')


BAG_HELP = ('the recording: a rosbag2 directory (metadata.yaml + .mcap files), a folder of '
            '.mcap files or one .mcap file; a file cut short is read up to the cut')
TRACK_HELP = ("track under the wheels for the filter's model: rigid, ballasted "
              "(config/tracks/) or a track YAML file; default: the parameters' (rigid)")


def _cmd_model(args) -> int:
    from ..model.summary import format_model_summary, model_summary
    from ..model.vehicle import load_vehicle
    from ..model.track_file import load_track
    summary = model_summary(load_vehicle(args.vehicle), load_track(args.track))
    print(json.dumps(summary, indent=2) if args.json else format_model_summary(summary))
    return 0


def _cmd_simulate(args) -> int:
    from .progress import Progress
    from ..sim.output import write_simulation
    from ..sim.scenario import load_scenario
    from ..sim.simulate import simulate
    scenario = load_scenario(args.scenario)
    export = getattr(args, 'export', None)
    if export:
        from ..sim.campaign import parse_formats
        export = parse_formats(export)          # a bad name fails before the simulation
    print(f'simulating {scenario.name!r}: {scenario.description}', file=sys.stderr)
    result = simulate(scenario, progress=Progress('simulate', enabled=not args.quiet))
    _report_contact(result)
    write_simulation(result, args.out, progress=Progress('write bag', enabled=not args.quiet))
    info = result.summary()
    print(f"wrote {args.out}: {info['sensors']} sensors x {info['samples_per_sensor']} samples, "
          f"{info['duration_s']:.1f} s, {info['distance_m']:.0f} m, {info['defects']} defects, "
          f"contact lost {100 * info['contact_loss_fraction']:.3f} % of wheel-time")
    if export:
        from ..sim.campaign import export_campaign
        written = export_campaign(result, args.out, export)
        names = ', '.join(path.name for paths in written.values() for path in paths)
        print(f'wrote {args.out}/campaign: {names} and mapping.yaml (for train-rough import)')
    return 0


def _cmd_import(args) -> int:
    from .campaign_import import format_import_summary, import_campaign
    from .progress import Progress
    from ..model.vehicle import load_vehicle
    summary = import_campaign(args.files, args.mapping, load_vehicle(args.vehicle), args.out,
                              progress=Progress('import', enabled=not args.quiet))
    print('\n'.join(format_import_summary(summary)))
    return 0


def _load_params(path, track=None):
    """Load the parameter file (default config/estimator.yaml); ``track`` replaces its track."""
    return _load_run_params(path, track)[0]


def _load_run_params(path, track=None):
    """Estimator and detector parameters from one file (its ``detector:`` section)."""
    from ..analysis.defects import detector_params_from_dict, DetectorParams
    from ..estimation.params import EstimatorParams, params_from_dict
    from ..io.yamlio import load_yaml
    from ..paths import config_path
    if not path and config_path('estimator.yaml').is_file():
        path = config_path('estimator.yaml')
    data = dict(load_yaml(path)) if path else {}
    detector = detector_params_from_dict(data.pop('detector', None), source=str(path)) \
        if path else DetectorParams()
    if isinstance(data.get('estimator'), dict):
        others = sorted(set(data) - {'estimator'})
        if others:
            raise UserError(f'{path}: {others[0]}: unknown section (estimator: and '
                            'detector: only, or the estimator\'s keys at the top level)')
        data = data['estimator']
    params = params_from_dict(data, source=str(path)) if path else EstimatorParams()
    if track is not None:
        params = params_from_dict({'track': track}, '--track', base=params)
    return params, detector


def _cmd_process(args) -> int:
    from .process import process_bag
    from .progress import Progress
    from ..model.vehicle import load_vehicle
    vehicle = load_vehicle(args.vehicle)
    params, detector = _load_run_params(args.params, args.track)
    from ..estimation.params import params_from_dict
    if args.calibrate:
        params = params_from_dict({'calibration': 'auto'}, '--calibrate', base=params)
    if args.section_m is not None:
        params = params_from_dict({'section_m': args.section_m}, '--section-m', base=params)
    summary = process_bag(args.bag, vehicle, args.out, params,
                          progress=Progress('process', enabled=not args.quiet),
                          detector_params=detector)
    print(format_process_summary(summary, args.out))
    return 0


def _cmd_calibrate(args) -> int:
    import time
    from pathlib import Path
    from .calibrate import format_calibration, write_calibration
    from .calibration_figure import calibration_figure
    from .process import open_recording
    from .progress import Progress
    from ..model.track_file import load_track
    from ..model.vehicle import load_vehicle
    from ..pipeline.calibration_pass import calibrate_recording
    from ..pipeline.sensor_defaults import for_recording
    if not args.length_m > 0:
        raise UserError(f'--length-m: must be > 0, got {args.length_m:g}')
    vehicle = load_vehicle(args.vehicle)
    track = load_track(args.track)
    # The fit's band follows the sensor's cut-off, as process's does.
    params, _ = for_recording(_load_params(args.params), args.bag)
    start = time.perf_counter()
    result = calibrate_recording(open_recording(Path(args.bag), vehicle), vehicle, track,
                                 params, length_m=args.length_m, track_choice=args.track_type,
                                 progress=Progress('calibrate', enabled=not args.quiet))
    path = write_calibration(result, args.out, args.bag)
    figure = calibration_figure(result, path.with_suffix('.png'))
    print('\n'.join(format_calibration(result)))
    print(f'wrote {path} and {figure} in {time.perf_counter() - start:.1f} s')
    return 0


def format_process_summary(summary, out_dir) -> str:
    """Describe in a few lines what ``process`` did and how well."""
    from ..analysis.spectra import format_band, format_section_bands
    scale = summary.get('odometry_scale', {'status': 'calibrated'})
    scale_text = (f"odometry scale error {summary['odometry_scale_error'] * 100:+.4f} %"
                  if scale['status'] == 'calibrated' else
                  f"odometry scale not calibrated ({scale['status']})")
    sections = summary.get('sections', {})
    lines = [f"processed {summary['bag']}: {summary['samples']} samples x {summary['sensors']} "
             f"sensors, {summary['duration_s']:.1f} s of data in {summary['processing_s']:.1f} s "
             f"({summary['realtime_factor']:.0f}x real time; filter alone "
             f"{summary['filter_realtime_factor']:.0f}x)",
             f"model: {summary['model']} ({summary['model_states']} states, "
             f"{summary.get('track', 'rigid')} track), filter: "
             f"{summary['filter']}, band {format_band(summary['identifiable_band_m'])}, "
             f"{scale_text}",
             f"sections of {sections.get('section_m', 100):g} m, 1/3-octave bands "
             f"{format_section_bands(sections.get('bands_m', []))}"]
    if scale['status'] != 'calibrated':
        lines.append(f"odometry scale: {scale['reason']}")
    if 'accuracy' in summary or 'defect_accuracy' in summary:
        from ..evaluation.run import format_evaluation
        lines += format_evaluation(summary)
    else:
        lines.append(f"defects: {summary['defects_found']} found")
    lines += [f'warning: {w}' for w in summary.get('warnings', [])]
    lines += [f'assumed: {a}' for a in summary.get('assumed_defaults', [])]
    lines.append(f'outputs in {out_dir}: roughness.csv, quality.csv, defects.csv, sections.csv, '
                 'summary.json, roughness.png, sections.png, report.html')
    quality = summary.get('quality', {})
    if quality:
        lines.append('valid: ' + ', '.join(
            f"{rail} rail {100 * q['valid_fraction']:.1f} %" for rail, q in quality.items()
            if q.get('valid_fraction') is not None) + ' of the bins (why not: quality.csv)')
    return '\n'.join(lines)


def _cmd_tune(args) -> int:
    import json
    from pathlib import Path
    from .progress import Progress
    from .tune import l_curve, l_curve_figure
    from ..model.vehicle import load_vehicle
    vehicle = load_vehicle(args.vehicle)
    params = _load_params(args.params, args.track)
    result = l_curve(args.bag, vehicle, params,
                     progress=Progress('tune', enabled=not args.quiet))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / 'lcurve.json').write_text(json.dumps(result, indent=2))
    l_curve_figure(result, out / 'lcurve.png')
    print(f"L-curve over Q_p = {result['q_p_m2'][0]:.0e} .. {result['q_p_m2'][-1]:.0e} m^2: "
          f"corner {result['corner_q_p_m2']:.1e}, proposed q_p_m2: "
          f"{result['proposed_q_p_m2']:.1e} (plateau reached); "
          f'figure {out / "lcurve.png"}')
    return 0


def _cmd_report(args) -> int:
    from .report import write_report
    print(f'wrote {write_report(args.out_dir)}')
    return 0


def _cmd_evaluate(args) -> int:
    from pathlib import Path
    from ..evaluation.run import evaluate_outputs, format_evaluation
    out_dir, truth_dir = Path(args.out_dir), Path(args.bag) / 'truth'
    if not truth_dir.is_dir():
        raise UserError(f'{args.bag}: no truth/ folder (only a simulated bag has one)')
    result = evaluate_outputs(out_dir, truth_dir, figure=not args.no_figure)
    print('\n'.join(format_evaluation(result)))
    if (out_dir / 'report.html').is_file():
        from .report import write_report
        write_report(out_dir)
    print(f'updated {out_dir / "summary.json"}' + ('' if args.no_figure else ', roughness.png')
          + (', report.html' if (out_dir / 'report.html').is_file() else ''))
    return 0


def _cmd_replay(args) -> int:
    from ..ros.replay import replay
    stats = replay(args.bag, rate=args.rate, loop=args.loop, clock=not args.no_clock,
                   topics=args.topics, discovery_s=args.discovery_s)
    print(f'replayed {stats.sent} messages from {args.bag}; at most '
          f'{stats.max_late_s * 1e3:.1f} ms late', file=sys.stderr)
    return 0


def _cmd_record(args) -> int:
    from ..ros.replay import record
    record(args.out, args.topics, duration_s=args.duration)
    return 0


def _report_contact(result) -> None:
    fraction = result.contact_loss_fraction
    if fraction > 0:
        worst = int(result.contact_loss_per_wheel.argmax())
        print(f'simulate: loss of contact on {100 * fraction:.3f} % of wheel-time (worst wheel '
              f'{result.vehicle.wheel_names()[worst]}: '
              f'{100 * result.contact_loss_per_wheel[worst]:.3f} %)', file=sys.stderr)


def _cmd_demo(args) -> int:
    from pathlib import Path
    from ..model.summary import format_model_summary, model_summary
    from ..model.vehicle import load_vehicle
    vehicle_path = default_vehicle_path()
    print(f'train-rough demo: default vehicle {vehicle_path}')
    print(format_model_summary(model_summary(load_vehicle(vehicle_path))))
    bag = Path(args.out) / 'bag'
    if (bag / 'metadata.yaml').is_file():
        print(f'\ntrain-rough demo: reusing the simulated bag {bag}')
    else:
        print(f'\ntrain-rough demo: simulating the default scenario into {bag}')
        # Through the parser: every option the subcommand has gets its default.
        _cmd_simulate(build_parser().parse_args(['simulate', '--scenario', 'default',
                                                 '--out', str(bag)]))
    out = Path(args.out) / 'processed'
    print(f'\ntrain-rough demo: processing {bag} into {out}')
    _cmd_process(build_parser().parse_args(['process', str(bag), '--vehicle', str(vehicle_path),
                                            '--out', str(out)]))
    print(f'\ntrain-rough demo: look at {out / "roughness.png"}')
    return 0


def _cmd_batch(args) -> int:
    """Process many bags on Dask into a condition store (:mod:`..fleet.batch`)."""
    from pathlib import Path
    from .progress import Progress
    from ..fleet.align import format_alignments
    from ..fleet.batch import check_job, Job, print_outcome, read_list, run_batch
    from ..fleet.store import Store
    import time
    defaults = Job(bag='', vehicle=args.vehicle, params=args.params, line=args.line)
    jobs = [Job(**dict(vars(defaults), bag=b)) for b in args.bags]
    if args.from_list:
        jobs += read_list(args.from_list, defaults)
    if not jobs:
        raise UserError('batch: no bags (give BAG... or --from LIST)')
    for number, job in enumerate(jobs, start=1):
        check_job(job, args.from_list if job.bag not in args.bags else f'bag {number}')
    start = time.perf_counter()
    outcomes = run_batch(jobs, args.out, workers=args.workers, scheduler=args.scheduler,
                         processes=not args.threads,
                         progress=Progress('batch', enabled=not args.quiet),
                         report=print_outcome,
                         on_aligned=lambda line, result: print(format_alignments(line, result)))
    count = {s: sum(o.status == s for o in outcomes) for s in ('ok', 'failed', 'skipped')}
    print(f"batch: {count['ok']} stored, {count['failed']} failed, {count['skipped']} skipped "
          f'in {time.perf_counter() - start:.1f} s; store {Path(args.out)} '
          f'({Store(args.out).size_bytes() / 1e6:.2f} MB)')
    return 1 if count['failed'] else 0


def _cmd_simulate_fleet(args) -> int:
    """Simulate a fleet's passes over one line into bags and a batch list (:mod:`..sim.fleet`)."""
    from .progress import Progress
    from ..sim.fleet import load_fleet, simulate_fleet
    fleet = load_fleet(args.fleet)
    print(f'simulating fleet {fleet.name!r}: {fleet.description}', file=sys.stderr)

    def report(line: str) -> None:
        if not args.quiet:
            print(f'simulate-fleet: {line}', file=sys.stderr, flush=True)

    outcome = simulate_fleet(fleet, args.out, report=report, progress_for=lambda pass_id: (
        Progress(f'  {pass_id}', enabled=not args.quiet and sys.stderr.isatty())))
    print(f'wrote {args.out}: {len(outcome.simulated)} passes simulated, {len(outcome.kept)} '
          f'kept, in {outcome.seconds:.1f} s; bag list {outcome.batch_list} '
          f'(train-rough batch --from {outcome.batch_list} --out STORE)')
    return 0


def _cmd_query(args) -> int:
    """Run SQL on a condition store with DuckDB (:mod:`..fleet.query`)."""
    from ..fleet.query import format_csv, format_json, format_table, run_query
    columns, rows = run_query(args.store, args.sql)
    formatter = format_csv if args.csv else format_json if args.json else format_table
    print(formatter(columns, rows))
    return 0


def _cmd_align(args) -> int:
    """Align every run of a line to its reference in the store (:mod:`..fleet.align`)."""
    from ..fleet.align import align_line, format_alignments
    from ..fleet.trends import lines_of
    if args.reference and not args.line and len(lines_of(args.store)) > 1:
        raise UserError('align: --reference needs --line (the store has several lines)')
    for line in lines_of(args.store, args.line):
        results = align_line(args.store, line, reference=args.reference,
                             window_m=args.window_m, max_shift_m=args.max_shift_m)
        print(format_alignments(line, results))
    return 0


def _cmd_condition(args) -> int:
    """Write the condition report of a store (:mod:`..fleet.condition`)."""
    from ..fleet.condition import check_limit, write_condition
    paths = write_condition(args.store, args.out, line=args.line,
                            limit_db=check_limit(args.limit_db))
    print('wrote ' + ', '.join(str(p) for p in paths.values()))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser of ``train-rough`` and its subcommands."""
    parser = argparse.ArgumentParser(
        prog='train-rough',
        description='Rail roughness from axle-box accelerations (Dual Kalman Filter).')
    sub = parser.add_subparsers(dest='command', required=True)

    p = sub.add_parser('model', help='print the full and reduced vehicle model')
    p.add_argument('--vehicle', default=str(default_vehicle_path()),
                   help='vehicle YAML file (default: the Manchester coach)')
    p.add_argument('--json', action='store_true', help='print a JSON object')
    p.add_argument('--track', default='rigid',
                   help='track under the wheels: rigid (default), ballasted (config/tracks/) '
                   'or a track YAML file')
    p.set_defaults(func=_cmd_model)

    p = sub.add_parser('simulate', help='simulate a scenario into a bag with its truth')
    p.add_argument('--scenario', default='default',
                   help='scenario name in config/scenarios/ or a YAML file (default: default)')
    p.add_argument('--out', required=True, help='bag directory to create')
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    p.add_argument('--export', metavar='FORMATS',
                   help='also write BAG/campaign/: the run as measurement files, comma-separated '
                        'csv,mat5,mat73,hdf5,parquet (or all), with their import mapping.yaml')
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser('import', help='measurement files (CSV, .mat, HDF5, Parquet) -> a bag')
    p.add_argument('files', nargs='+', metavar='FILE',
                   help='the files of one run, in order (gaps between them kept as gaps)')
    p.add_argument('--mapping', required=True,
                   help='import mapping YAML: columns, units, sensors '
                        '(config/import/mapping_example.yaml)')
    p.add_argument('--vehicle', default=str(default_vehicle_path()),
                   help='vehicle YAML file naming the sensors (default: the Manchester coach)')
    p.add_argument('--out', required=True, help='bag directory to create')
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    p.set_defaults(func=_cmd_import)

    p = sub.add_parser('process', help='estimate roughness from a bag (offline)')
    p.add_argument('bag', help=BAG_HELP)
    p.add_argument('--vehicle', required=True, help='vehicle YAML file')
    p.add_argument('--out', required=True, help='output directory')
    p.add_argument('--params', help='estimator parameter YAML (default config/estimator.yaml)')
    p.add_argument('--track', help=TRACK_HELP)
    p.add_argument('--calibrate', action='store_true',
                   help='calibrate the vehicle and track on the recording first (its first '
                        'km) and process with the calibrated model (OUT/calibration.yaml)')
    p.add_argument('--section-m', type=float, metavar='M',
                   help="section length of sections.csv (m); default the parameters' "
                        'section_m (100)')
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    p.set_defaults(func=_cmd_process)

    p = sub.add_parser('calibrate', help='identify the vehicle and track values from a bag')
    p.add_argument('bag', help=BAG_HELP)
    p.add_argument('--vehicle', required=True, help='vehicle YAML file (the values given)')
    p.add_argument('--track', default='rigid',
                   help='the track given (rigid, ballasted or a file; the fit also tries the '
                        'other type and keeps the better)')
    p.add_argument('--out', required=True, help='calibration file to write (.yaml); its '
                   'figure goes beside it (.png)')
    p.add_argument('--length-m', type=float, default=1000.0,
                   help='metres of data from the start to calibrate on (default 1000)')
    p.add_argument('--track-type', choices=('auto', 'rigid', 'ballasted'), default='auto',
                   help='auto (default): the data choose; or fix the type')
    p.add_argument('--params', help='estimator parameter YAML (default config/estimator.yaml)')
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    p.set_defaults(func=_cmd_calibrate)

    p = sub.add_parser('tune', help='propose the input noise Q_p from the L-curve')
    p.add_argument('bag', help=BAG_HELP)
    p.add_argument('--vehicle', required=True, help='vehicle YAML file')
    p.add_argument('--params', help='estimator parameter YAML (default config/estimator.yaml)')
    p.add_argument('--track', help=TRACK_HELP)
    p.add_argument('--out', default='tune_out', help='folder for lcurve.png and lcurve.json')
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    p.set_defaults(func=_cmd_tune)

    p = sub.add_parser('report', help='write OUT_DIR/report.html for a processed run')
    p.add_argument('out_dir', help='the output folder of `train-rough process`')
    p.set_defaults(func=_cmd_report)

    p = sub.add_parser('evaluate', help="score a processed run against its simulated bag's "
                       'truth/ (process does it when the bag has one)')
    p.add_argument('out_dir', help='the output folder of `train-rough process`')
    p.add_argument('bag', help='the simulated bag (its truth/ folder)')
    p.add_argument('--no-figure', action='store_true',
                   help='do not draw roughness.png again with the truth')
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser('replay', help='publish a bag on its topics with its timing')
    p.add_argument('bag', help=BAG_HELP)
    p.add_argument('--rate', type=float, default=1.0, help='times real time (default 1)')
    p.add_argument('--loop', action='store_true', help='start again at the end')
    p.add_argument('--no-clock', action='store_true', help='do not publish /clock')
    p.add_argument('--topics', nargs='+', help='only these topics')
    p.add_argument('--discovery-s', type=float, default=3.0,
                   help='wait up to this long for every topic to have a subscriber before '
                        'sending (default 3)')
    p.set_defaults(func=_cmd_replay)

    p = sub.add_parser('record', help='record topics into a rosbag2 MCAP bag')
    p.add_argument('out', help='bag directory to create')
    p.add_argument('--topics', nargs='+', required=True,
                   help='e.g. /roughness_node/roughness/left /roughness_node/defects')
    p.add_argument('--duration', type=float, default=0.0, help='seconds (0: until Ctrl-C)')
    p.set_defaults(func=_cmd_record)

    p = sub.add_parser('batch', help='process many bags in parallel (Dask) into a condition '
                       'store (Parquet)')
    p.add_argument('bags', nargs='*', metavar='BAG', help=BAG_HELP)
    p.add_argument('--from', dest='from_list', metavar='LIST',
                   help='bag list, CSV or YAML: bag, vehicle, params, line, direction, '
                        'start_chainage_m per bag (docs/fleet.md)')
    p.add_argument('--vehicle', default=str(default_vehicle_path()),
                   help='vehicle YAML file of the bags the list does not give one for '
                        '(default: the Manchester coach)')
    p.add_argument('--params', help='estimator parameter YAML (default config/estimator.yaml)')
    p.add_argument('--line', default='default',
                   help='line (track) name the runs are stored under (default: default)')
    p.add_argument('--out', required=True, help='the store folder (created or added to)')
    p.add_argument('--workers', type=int, default=2,
                   help='local Dask workers, one thread each (default 2)')
    p.add_argument('--scheduler', metavar='ADDRESS',
                   help='an existing Dask scheduler (tcp://host:8786) instead of a local '
                        'cluster; the workers must see the same paths')
    p.add_argument('--threads', action='store_true',
                   help='local workers as threads of this process (quicker to start, for a '
                        'few short bags)')
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    p.set_defaults(func=_cmd_batch)

    p = sub.add_parser('simulate-fleet', help='simulate a fleet: many passes over one line '
                       '(bags, truth, a batch list)')
    p.add_argument('fleet', metavar='FLEET',
                   help='fleet file: a name in config/fleets/ (small, year) or a YAML file')
    p.add_argument('--out', required=True, help='folder to write (passes/, truth/, '
                   'vehicles/, batch.csv); passes already there are kept')
    p.add_argument('--quiet', action='store_true', help='no progress on stderr')
    p.set_defaults(func=_cmd_simulate_fleet)

    p = sub.add_parser('query', help='SQL (DuckDB) on a condition store')
    p.add_argument('store', help='the store folder of `train-rough batch`')
    p.add_argument('sql', help='the query; views bins, sections, defects, quality, runs '
                   '(wheels) (docs/fleet.md)')
    form = p.add_mutually_exclusive_group()
    form.add_argument('--csv', action='store_true', help='print CSV')
    form.add_argument('--json', action='store_true', help='print JSON')
    p.set_defaults(func=_cmd_query)

    p = sub.add_parser('align', help="register the runs of a store's line(s) to a reference "
                       'run (offset, odometry drift; written into the runs table)')
    p.add_argument('store', help='the store folder of `train-rough batch`')
    p.add_argument('--line', help='only this line (default: every line of the store)')
    p.add_argument('--reference', metavar='RUN',
                   help='the run id to align to (default: the first run of the line by date)')
    p.add_argument('--window-m', type=float, default=200.0,
                   help='correlation window (m, half overlapping; default 200)')
    p.add_argument('--max-shift-m', type=float, default=50.0,
                   help='largest offset searched (m, default 50: two starts +-20 m apart)')
    p.set_defaults(func=_cmd_align)

    p = sub.add_parser('condition', help='the condition over time of a store: HTML report '
                       '(trends, grinding need, defect histories), runs.csv, '
                       'track_defects.csv')
    p.add_argument('store', help='the store folder of `train-rough batch`')
    p.add_argument('--out', required=True, help='output folder (created)')
    p.add_argument('--line', help='only this line (default: every line of the store)')
    p.add_argument('--limit-db', type=float, metavar='X',
                   help='the limit level in every band (dB re 1 um; default: ISO 3095)')
    p.set_defaults(func=_cmd_condition)

    p = sub.add_parser('demo', help='the main job on the embedded default')
    p.add_argument('--out', default='demo_out', help='output folder')
    p.set_defaults(func=_cmd_demo)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``train-rough`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except UserError as exc:
        print(f'train-rough: error: {exc}', file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into head and closed: not an error of ours
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print('train-rough: interrupted', file=sys.stderr)
        return 130


def console_main() -> None:
    """Run :func:`main` as the console script, then leave without the slow teardown.

    Everything is written and closed by then; tearing down numba, matplotlib and the thread
    pools took 0.3-0.45 s of a 3 s run. Tests call :func:`main` and keep the normal exit.
    """
    status = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)


if __name__ == '__main__':
    sys.exit(main())
