"""Live: the track watch flags a stiff zone from a calibration file, as offline does."""
import pytest

from train_rough_ros.app.process import process_bag
from train_rough_ros.estimation.params import params_from_dict
from train_rough_ros.io.bag import imu_topic
from train_rough_ros.io.mcap_stream import BagStream
from train_rough_ros.model.linear import Track
from train_rough_ros.pipeline.offline import given_variance, sensor_blocks
from train_rough_ros.pipeline.live import LiveEstimator
from train_rough_ros.sim.track_line import TrackVariation, Zone

ZONE_M = (250.0, 300.0)


@pytest.mark.slow
def test_the_node_pipeline_warns_of_a_stiff_zone(runs, tmp_path):
    """Calibrated offline, then run live with the file: the zone shows in the status."""
    variation = TrackVariation(zones=(Zone(*ZONE_M, pad_factor=3.0, ballast_factor=4.0,
                                           transition_m=5.0),))
    bag, vehicle = runs('no_defects', length_m=450.0, track=Track(),
                        track_variation=variation)
    process_bag(bag, vehicle, tmp_path / 'out', params_from_dict({'calibration': 'auto'}),
                figure=False)
    params = params_from_dict({'calibration': str(tmp_path / 'out' / 'calibration.yaml')})
    live = LiveEstimator(vehicle, params, 1000.0, max_speed_mps=20.0)
    topics = [imu_topic(s.name) for s in vehicle.sensors]
    for batch in BagStream(bag).batches():
        for i, block in sensor_blocks(batch, topics):
            live.add_imu_batch(i, block.stamp_ns, block.accel_z_mps2, None,
                               given_variance(block))
        if batch.odom is not None and len(batch.odom.stamp_ns):
            live.add_odometry(batch.odom.stamp_ns, batch.odom.distance_m, batch.odom.speed_mps)
        live.process()
    live.process(flush=True)
    ok, message, values = live.calibration_status()
    assert not ok and 'differs from the calibrated model' in message
    zones = values['track differs from the calibrated model (last km)']
    start = float(zones.split('-')[0])
    assert abs(start - ZONE_M[0]) <= 10.0, zones
