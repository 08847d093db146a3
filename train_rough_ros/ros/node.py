"""``roughness_node``: live rail roughness and defect alerts from axle-box Imu + Odometry.

Subscribes (sensor-data QoS, raw CDR) to one ``sensor_msgs/Imu`` topic per axle-box sensor and
to ``nav_msgs/Odometry``; a timer takes the samples waiting in the Imu subscriptions, hands
them to the shared streaming estimator (:class:`train_rough_ros.pipeline.live.LiveEstimator`) and
publishes

* ``~/roughness/left``, ``~/roughness/right`` (``geometry_msgs/PointStamped``, reliable): one
  message per finished chainage bin, ``point.x`` chainage (m), ``point.z`` roughness (m),
  ``point.y`` its standard deviation (m; NaN: not known);
* ``~/defects`` (``diagnostic_msgs/DiagnosticArray``, reliable, transient local): one status
  per detected defect;
* ``~/quality`` (``diagnostic_msgs/DiagnosticArray``, reliable): one status per completed
  stretch where a rail's estimate does not hold (``quality/<rail>``, message the reason,
  values ``from_m``, ``to_m``, ``rail``, ``reason``: the rows of ``quality.csv``);
* ``/diagnostics`` at 1 Hz: input rates, drops, latency, filter state, model calibration.

Parameters are declared with descriptors (``config/node.yaml`` documents each); a wrong one
stops the node at start with one line.

Why the Imu subscriptions have no callbacks: at 8 x 1 kHz, rclpy's executor costs ~60-80 us per
message in Python, 50-90 % of a core, and falls behind in bursts. The Imu subscriptions
therefore belong to a callback group that no executor runs (:class:`PolledGroup`); their
messages wait in the DDS history (``input_queue_depth``) and the processing timer takes them
all at once (~3 us each), with their reception time and publication sequence number, so
transport losses are counted. Odometry (50-200 Hz) and the timers use the executor.
"""
import sys
import time
from dataclasses import fields, replace
from pathlib import Path

import numpy as np

from ..analysis.defects import detector_params_from_dict, DetectorParams
from ..estimation.dkf import warm_up
from ..errors import UserError
from ..pipeline.live import EventLog, LiveEstimator
from ..pipeline.sensor_defaults import resolve_sensor
from ..estimation.params import EstimatorParams, params_from_dict
from ..analysis.plausibility import IMPLAUSIBLE_EXCESS_DB
from ..analysis.spectra import format_band
from ..paths import default_vehicle_path
from ..model.discretize import BAND_FRACTION_OF_FS
from ..model.vehicle import load_vehicle, sensors_from_list

NODE_NAME = 'roughness_node'
_ESTIMATOR_SKIP = {'r_mps2_sq', 'shortest_wavelength_m', 'max_speed_mps', 'sensor_delay_s',
                   'anti_alias_cutoff_hz'}
_DESCRIPTIONS = {
    'calibration': 'the model: off (the files given), auto (self-calibrate on the first 500 m, '
                   're-fit every 2 km) or a calibration file (train-rough calibrate)'}


def _polled_group():
    """Return a callback group whose members no executor runs (see the module doc)."""
    from rclpy.callback_groups import CallbackGroup

    class PolledGroup(CallbackGroup):
        def can_execute(self, entity) -> bool:
            return False

        def beginning_execution(self, entity) -> bool:
            return False

        def ending_execution(self, entity) -> None:
            pass
    return PolledGroup()


def _descriptor(description: str, read_only: bool = True, dynamic_typing: bool = False):
    from rcl_interfaces.msg import ParameterDescriptor
    return ParameterDescriptor(description=description, read_only=read_only,
                               dynamic_typing=dynamic_typing)


class RoughnessNode:
    """The node: parameters, subscriptions, timer, publishers. Logic lives in LiveEstimator."""

    def __init__(self, node):
        self.node = node
        self._declare()
        vehicle = self._vehicle()
        self.vehicle = vehicle
        params = self._estimator_params()
        r = node.get_parameter('r_mps2_sq').value
        self.live = LiveEstimator(
            vehicle, params, node.get_parameter('sampling_rate_hz').value,
            r_mps2_sq=r if r > 0 else None,
            max_speed_mps=node.get_parameter('max_speed_mps').value,
            detector=self._detector_params(),
            hold_s=node.get_parameter('group_hold_s').value,
            odom_timeout_s=node.get_parameter('odom_timeout_s').value,
            clock=time.time)                 # wall time, as the DDS reception stamps
        warm_up()                     # the compiled filter, before the first sample arrives
        self._subscribe()
        self._advertise()
        self._last_diag = {}
        self._events = EventLog(period_s=10.0)       # what /diagnostics counts, in the log
        node.create_timer(node.get_parameter('processing_period_s').value, self._process)
        node.create_timer(1.0, self._diagnostics)
        node.get_logger().info(
            f'{len(vehicle.sensors)} sensors on {vehicle.name!r}; model '
            f'{params.model}, filter {params.filter}; band '
            f'{format_band([self.live.estimator.shortest_m, params.longest_wavelength_m])}; '
            f'bins final ~{self._final_distance_m():.1f} m behind the leading wheelset; '
            f'calibration {params.calibration}')
        if self.sensor['delay_s']['source'] == 'assumed':
            node.get_logger().warning(
                'sensor_delay_s not given: 0 s assumed (each ms of true anti-alias delay '
                'places the roughness speed x 1 ms too far ahead); set it to the sensors\' '
                'group delay')

    # ------------------------------------------------------------- parameters
    def _declare(self) -> None:
        n = self.node
        d = _descriptor
        n.declare_parameter('vehicle_file', '',
                            d('vehicle YAML (masses, suspension, geometry, sensors); "": the '
                              'installed Manchester coach'))
        n.declare_parameter('sensor_names', [''], d('sensor names; [""]: the vehicle file\'s'))
        n.declare_parameter('sensor_topics', [''],
                            d('Imu topic per sensor; [""]: <name>/imu/data_raw'))
        n.declare_parameter('sensor_frame_ids', [''],
                            d('expected header.frame_id per sensor (others are dropped and '
                              'counted); [""]: not checked'))
        n.declare_parameter('sensor_wheelsets', [0],
                            d('wheelset (1..4) per sensor; [0]: the vehicle file\'s'))
        n.declare_parameter('sensor_sides', [''],
                            d('left/right per sensor; [""]: the vehicle file\'s'))
        n.declare_parameter('odom_topic', 'odom', d('nav_msgs/Odometry topic'))
        n.declare_parameter('input_queue_depth', 2000,
                            d('history depth of the Imu topics: samples wait there between '
                              'processing periods'))
        n.declare_parameter('odom_timeout_s', 1.0, d('samples wait this long for odometry'))
        n.declare_parameter('sampling_rate_hz', 1000.0, d('nominal axle-box sampling rate'))
        n.declare_parameter('max_speed_mps', 20.0,
                            d('line speed; sets the band\'s short end: v_max / '
                              f'({BAND_FRACTION_OF_FS} fs)'))
        n.declare_parameter('r_mps2_sq', -1.0,
                            d('measurement noise (m/s^2)^2; <= 0: the Imu covariance, else '
                              'default_r_mps2_sq'))
        n.declare_parameter('shortest_wavelength_m', 0.0, d('band short end; 0: from speed'))
        n.declare_parameter('sensor_delay_s', -1.0,
                            d("group delay of the sensors' anti-alias filter (s); < 0: "
                              'unknown, 0 assumed and said in /diagnostics'))
        n.declare_parameter('anti_alias_cutoff_hz', -1.0,
                            d("-3 dB cut-off of the sensors' anti-alias filter (Hz; the band "
                              'ends at 0.8 of it); <= 0: 0.4 sampling_rate_hz assumed'))
        n.declare_parameter('processing_period_s', 0.05, d('how often buffered samples run'))
        n.declare_parameter('group_hold_s', 1.0, d('wait for a silent sensor this long'))
        n.declare_parameter('output_frame_id', 'track', d('header.frame_id of the bins'))
        for f in fields(EstimatorParams):
            if f.name in _ESTIMATOR_SKIP:
                continue
            default = getattr(EstimatorParams(), f.name)
            # calibration: a bare off on the command line reads as the boolean false.
            n.declare_parameter(f.name, default, d(
                _DESCRIPTIONS.get(f.name, f'estimator: {f.name} (see params.py)'),
                dynamic_typing=f.name == 'calibration'))
        for f in fields(DetectorParams):
            default = getattr(DetectorParams(), f.name)
            value = list(default) if isinstance(default, tuple) else default
            n.declare_parameter(f'detector.{f.name}', value, d(f'defect detector: {f.name}'))

    def _estimator_params(self) -> EstimatorParams:
        values = {f.name: self.node.get_parameter(f.name).value
                  for f in fields(EstimatorParams) if f.name not in _ESTIMATOR_SKIP}
        if values['calibration'] is False:
            values['calibration'] = 'off'
        shortest = self.node.get_parameter('shortest_wavelength_m').value
        delay = self.node.get_parameter('sensor_delay_s').value
        values['sensor_delay_s'] = delay if delay >= 0 else None
        cutoff = self.node.get_parameter('anti_alias_cutoff_hz').value
        values['anti_alias_cutoff_hz'] = cutoff if cutoff > 0 else None
        params = params_from_dict(values, source=f'{NODE_NAME} parameters')
        # A node has no recording to describe its sensor: the parameter, or assumed.
        params, self.sensor = resolve_sensor(params, None)
        return replace(params, shortest_wavelength_m=shortest if shortest > 0 else None)

    def _detector_params(self) -> DetectorParams:
        values = {f.name: self.node.get_parameter(f'detector.{f.name}').value
                  for f in fields(DetectorParams)}
        return detector_params_from_dict(values, source=f'{NODE_NAME} parameters')

    def _vehicle(self):
        value = self.node.get_parameter('vehicle_file').value
        path = Path(value) if value else default_vehicle_path()
        vehicle = load_vehicle(path)
        names = [s for s in self.node.get_parameter('sensor_names').value if s]
        if not names:
            return vehicle
        wheelsets = list(self.node.get_parameter('sensor_wheelsets').value)
        sides = list(self.node.get_parameter('sensor_sides').value)
        if len(wheelsets) != len(names) or len(sides) != len(names):
            raise UserError(f'{NODE_NAME}: sensor_names, sensor_wheelsets and sensor_sides '
                            'must have the same length')
        entries = [{'name': n, 'wheelset': w, 'side': s}
                   for n, w, s in zip(names, wheelsets, sides)]
        sensors = sensors_from_list(entries, f'{NODE_NAME} parameters', key='sensor')
        return replace(vehicle, sensors=tuple(sensors))

    def _final_distance_m(self) -> float:
        """How far behind the leading wheelset bins become final (trailing wheel + FIR)."""
        offsets = self.vehicle.wheelset_offsets_m
        return (max(offsets) - min(offsets)) + len(self.live.estimator.taps) // 2 * \
            self.live.params.bin_m

    # ------------------------------------------------------------- wiring
    def _subscribe(self) -> None:
        from nav_msgs.msg import Odometry
        from rclpy.qos import qos_profile_sensor_data, QoSProfile
        from sensor_msgs.msg import Imu
        # Sensor-data QoS (best effort: matches best-effort and reliable publishers), with a
        # history deep enough for the samples of a few processing periods.
        depth = self.node.get_parameter('input_queue_depth').value
        period_s = self.node.get_parameter('processing_period_s').value
        if depth < 4 * period_s * self.live.fs_hz:
            raise UserError(f'{NODE_NAME}: input_queue_depth {depth} holds less than 4 '
                            f'processing periods of samples ({period_s} s at '
                            f'{self.live.fs_hz:g} Hz)')
        sensor_qos = QoSProfile(depth=depth, reliability=qos_profile_sensor_data.reliability,
                                durability=qos_profile_sensor_data.durability)
        n_sensors = len(self.vehicle.sensors)
        topics = [t for t in self.node.get_parameter('sensor_topics').value if t]
        frames = [f for f in self.node.get_parameter('sensor_frame_ids').value if f]
        for name, values in (('sensor_topics', topics), ('sensor_frame_ids', frames)):
            if values and len(values) != n_sensors:
                raise UserError(f'{NODE_NAME}: {name} has {len(values)} entries for '
                                f'{n_sensors} sensors')
        self.topics = topics or [f'{s.name}/imu/data_raw' for s in self.vehicle.sensors]
        self.frames = frames or [''] * n_sensors
        group = _polled_group()
        self.imu_subscriptions = [
            self.node.create_subscription(Imu, topic, lambda _: None, sensor_qos, raw=True,
                                          callback_group=group)
            for topic in self.topics]
        self.lost = [0] * n_sensors
        self.wrong_frame = [0] * n_sensors
        self._sequence = [0] * n_sensors
        self.bad_messages = 0
        from .conversions import OdometryReader
        odom_reader = OdometryReader()

        def on_odometry(raw: bytes) -> None:
            try:
                self.live.add_odometry(*odom_reader.read(raw))
            except ValueError:
                self.bad_messages += 1
        self.node.create_subscription(Odometry, self.node.get_parameter('odom_topic').value,
                                      on_odometry, sensor_qos, raw=True)

    def _take_imu(self) -> None:
        """Take every Imu message waiting in the subscriptions into the estimator's buffers."""
        from sensor_msgs.msg import Imu
        from .conversions import decode_imu_batch
        for i, subscription in enumerate(self.imu_subscriptions):
            raws, received_ns, sequence = [], [], []
            with subscription.handle:
                take = subscription.handle.take_message
                while (taken := take(Imu, True)) is not None:
                    raws.append(taken[0])
                    received_ns.append(taken[1]['received_timestamp'])
                    sequence.append(taken[1]['publication_sequence_number'] or 0)
            if not raws:
                continue
            # Gaps in the publisher's sequence numbers: samples lost in transport or pushed
            # out of a full history. A restarted publisher starts again at 1 (not a loss).
            # Before the first message the count is unknown (the node may start late).
            previous = [self._sequence[i]] if self._sequence[i] else []
            steps = np.diff(np.array(previous + sequence, dtype=np.int64))
            gaps = steps[(steps > 1) & (steps < 1_000_000)]
            self.lost[i] += int((gaps - 1).sum())
            self._sequence[i] = sequence[-1]
            decoded = decode_imu_batch(raws, self.frames[i])
            self.bad_messages += decoded.undecodable
            self.wrong_frame[i] += decoded.wrong_frame
            arrival_s = np.array(received_ns, dtype=float)[decoded.taken] * 1e-9
            variance = float(decoded.variance_mps2_sq[0]) if len(decoded.taken) else None
            self.live.add_imu_batch(i, decoded.stamp_ns, decoded.accel_z_mps2, arrival_s,
                                    variance)

    def _advertise(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub_bins = {rail: self.node.create_publisher(PointStamped, f'~/roughness/{rail}',
                                                          reliable)
                         for rail in ('left', 'right')}
        self.pub_defects = self.node.create_publisher(DiagnosticArray, '~/defects', latched)
        self.pub_quality = self.node.create_publisher(DiagnosticArray, '~/quality', reliable)
        self.pub_diag = self.node.create_publisher(DiagnosticArray, '/diagnostics', 10)

    # ------------------------------------------------------------- timers
    def _process(self) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus
        from ..io.cdr import encode_point_stamped
        from .conversions import defect_array, quality_array
        self._take_imu()
        out = self.live.process()
        now = self.node.get_clock().now()
        frame = self.node.get_parameter('output_frame_id').value
        for rail, bins in out['bins'].items():
            publish = self.pub_bins[rail].publish
            finite = np.isfinite(bins.roughness_m)
            if finite.any():
                std = None if bins.std_m is None else bins.std_m[finite]
                raw = encode_point_stamped(now.nanoseconds, bins.chainage_m[finite],
                                           bins.roughness_m[finite], frame, std)
                for row in raw:
                    publish(row.tobytes())
        if out['quality']:
            self.pub_quality.publish(quality_array(now.to_msg(), out['quality'],
                                                   DiagnosticStatus.WARN))
        self._publish_wheel_flats(out['wheel_flats'], now)
        for defect in out['defects']:
            level = DiagnosticStatus.ERROR if defect.severe else DiagnosticStatus.WARN
            self.pub_defects.publish(defect_array(now.to_msg(), defect, level))
            self.node.get_logger().warning(
                f'defect: {defect.kind} on the {defect.rail} rail at {defect.chainage_m:.2f} m, '
                f'{defect.depth_m * 1e3:.2f} mm deep, score {defect.score:.2f}')

    def _diagnostics(self) -> None:
        """Publish ``/diagnostics`` (inputs, odometry, filter) and log what changed."""
        from diagnostic_msgs.msg import DiagnosticArray
        h = self.live.health
        previous = self._last_diag or {'received': list(h.received), 'odom': 0}
        rates = [a - b for a, b in zip(h.received, previous['received'])]
        odom_rate = h.odometry_received - previous['odom']
        self._last_diag = {'received': list(h.received), 'odom': h.odometry_received}
        silent = self.live.odometry_silent()
        est = self.live.estimator
        stopped = bool(est.odometry.v_mps.size and est.odometry.v_mps[-1]
                       < self.live.params.min_speed_mps)
        implausible = self.live.implausible_rails()
        array = DiagnosticArray()
        array.header.stamp = self.node.get_clock().now().to_msg()
        array.status = (self._input_statuses(rates) + [self._odometry_status(odom_rate, silent),
                        self._filter_status(stopped, implausible), self._calibration_status(),
                        self._support_status()] + self._wheel_statuses())
        self.pub_diag.publish(array)
        self._log_events(silent, stopped, implausible)
        for line in self.live.calibration_events():
            self.node.get_logger().info(line)

    def _input_statuses(self, rates) -> list:
        from diagnostic_msgs.msg import DiagnosticStatus
        from .conversions import status
        h, nominal, statuses = self.live.health, self.live.fs_hz, []
        for i, sensor in enumerate(self.vehicle.sensors):
            low = rates[i] < 0.9 * nominal
            level = DiagnosticStatus.WARN if low else DiagnosticStatus.OK
            statuses.append(status(
                f'{NODE_NAME}: input {sensor.name}', level,
                'Frequency too low' if low else 'OK',
                {'Actual frequency (Hz)': float(rates[i]), 'Target frequency (Hz)': nominal,
                 'topic': self.topics[i], 'received': h.received[i], 'invalid': h.invalid[i],
                 'late': h.late[i], 'duplicates': h.duplicates[i],
                 'lost in transport': self.lost[i], 'wrong frame id': self.wrong_frame[i]},
                hardware_id=sensor.name))
        return statuses

    def _odometry_status(self, odom_rate: int, silent: bool):
        from diagnostic_msgs.msg import DiagnosticStatus
        from .conversions import status
        h = self.live.health
        return status(
            f'{NODE_NAME}: odometry', DiagnosticStatus.WARN if silent else DiagnosticStatus.OK,
            'No odometry' if silent else 'OK',
            {'Actual frequency (Hz)': float(odom_rate), 'late': h.odometry_late,
             'dropped samples waiting for odometry': h.dropped_no_odometry})

    def _filter_status(self, stopped: bool, implausible):
        from diagnostic_msgs.msg import DiagnosticStatus
        from .conversions import status
        h, est = self.live.health, self.live.estimator
        latencies = np.array(h.latencies_s[-200:]) if h.latencies_s else np.zeros(1)
        excess = {f'{rail} rail: worst band above ISO 3095, recent sections (dB)':
                  ', '.join(f'{e:.0f}' for e in monitor.excess_db)
                  for rail, monitor in sorted(self.live.levels.items())}
        return status(
            f'{NODE_NAME}: filter',
            DiagnosticStatus.WARN if implausible else DiagnosticStatus.OK,
            ('roughness implausibly high: check the vehicle file and the track'
             if implausible else 'stopped: nothing binned' if stopped else 'running'),
            {'model': self.live.params.model, 'track': self.live.track_name,
             'filter': self.live.params.filter, **excess,
             'sensor delay (s)': f"{self.sensor['delay_s']['value']:g} "
                                 f"({self.sensor['delay_s']['source']})",
             'odometry scale': est.scale_calibration_status()['status'],
             'odometry scale error': est.scale_error, 'filter resets (gaps)': est.counters.resets,
             'resets (time jumps)': h.resets_time_jump, 'bins published': h.bins_published,
             'defects': h.defects, 'latency p50 (s)': float(np.percentile(latencies, 50)),
             'latency p99 (s)': float(np.percentile(latencies, 99)),
             'undecodable messages': self.bad_messages})

    def _calibration_status(self):
        """Report the model in use: mode, self-calibration state, values given and in use."""
        from diagnostic_msgs.msg import DiagnosticStatus
        from .conversions import status
        ok, message, values = self.live.calibration_status()
        return status(f'{NODE_NAME}: calibration',
                      DiagnosticStatus.OK if ok else DiagnosticStatus.WARN, message, values)

    def _publish_wheel_flats(self, flats, now) -> None:
        """Each wheel flat once, on ``~/defects`` (kind ``wheel_flat``) and in the log."""
        from diagnostic_msgs.msg import DiagnosticStatus
        from .conversions import wheel_flat_array
        from ..analysis.wheels_csv import wheel_name
        from ..model.vehicle import rail_of_wheel
        for wheel, flat in flats:
            name = wheel_name(wheel)
            self.pub_defects.publish(wheel_flat_array(now.to_msg(), name, rail_of_wheel(wheel),
                                                      flat, DiagnosticStatus.ERROR))
            self.node.get_logger().warning(
                f'wheel flat on {name}: {flat.depth_m * 1e3:.2f} mm deep, '
                f'{flat.length_m * 1e3:.0f} mm long')

    def _wheel_statuses(self) -> list:
        """One ``/diagnostics`` status per instrumented wheel (empty until the first look)."""
        from diagnostic_msgs.msg import DiagnosticStatus
        from .conversions import wheel_status
        from ..analysis.wheels_csv import wheel_name
        return [wheel_status(f'{NODE_NAME}: wheel {wheel_name(wheel)}',
                             DiagnosticStatus.WARN if condition.flats else DiagnosticStatus.OK,
                             estimate, condition)
                for wheel, estimate, condition in self.live.wheels.conditions]

    def _support_status(self):
        """Report the track's support: sleeper spacing and line per rail, voids found."""
        from diagnostic_msgs.msg import DiagnosticStatus
        from .conversions import status
        stage = self.live.support
        found = any(line.spacing_m for line in stage.lines.values())
        return status(f'{NODE_NAME}: support', DiagnosticStatus.OK,
                      'sleeper line removed' if found else 'no sleeper line',
                      stage.status_values())

    def _log_events(self, silent: bool, stopped: bool, implausible) -> None:
        h, est = self.live.health, self.live.estimator
        counters = {
            'samples late or out of order, dropped': sum(h.late),
            'duplicated samples, dropped': sum(h.duplicates),
            'NaN/inf readings, dropped': sum(h.invalid),
            'samples lost in transport': sum(self.lost),
            'messages with an unexpected frame id, dropped': sum(self.wrong_frame),
            'undecodable messages': self.bad_messages,
            'filter restarts after a gap in all sensors': est.counters.resets,
            'restarts after a backward time jump': h.resets_time_jump,
            'samples dropped waiting for odometry': h.dropped_no_odometry,
            'odometry messages late, dropped': h.odometry_late,
        }
        states = {'no odometry': silent, 'train stopped, nothing binned': stopped}
        for rail in self.live.levels:
            states[f'{rail} rail: roughness more than {IMPLAUSIBLE_EXCESS_DB:.0f} dB above '
                   'ISO 3095, implausible: check the vehicle file and the track (the filter '
                   f'assumes {self.live.track_name} track)'] = rail in implausible
        for line in self._events.lines(counters, states, time.monotonic()):
            self.node.get_logger().warning(line)


def main(argv=None) -> int:
    """Entry point of ``roughness_node`` (``ros2 run`` and the console script)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from .transport import use_packaged_profile
    profile = use_packaged_profile()
    rclpy.init(args=argv if argv is not None else sys.argv)
    node = rclpy.create_node(NODE_NAME)
    try:
        RoughnessNode(node)
    except UserError as exc:
        print(f'{NODE_NAME}: error: {exc}', file=sys.stderr)
        node.destroy_node()
        rclpy.try_shutdown()
        return 2
    if profile:
        node.get_logger().info(f'Fast DDS profile {profile} (deep shared-memory queue for the '
                               'sensor rate; set FASTRTPS_DEFAULT_PROFILES_FILE to use yours)')
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001
        # SIGTERM shuts the context down from rclpy's signal handler; the executor may then
        # fail building its wait set (RCLError) instead of raising ExternalShutdownException.
        if rclpy.ok():
            raise
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
