"""Live: the track watch flags a stiff zone from a calibration file, as offline does."""
import pytest

from conftest import STIFF_ZONE_M

from train_rough_ros.estimation.params import params_from_dict
from train_rough_ros.io.bag import imu_topic
from train_rough_ros.io.mcap_stream import BagStream
from train_rough_ros.pipeline.offline import given_variance, sensor_blocks
from train_rough_ros.pipeline.live import LiveEstimator


@pytest.mark.slow
def test_the_node_pipeline_warns_of_a_stiff_zone(stiff_zone_calibrated):
    """Calibrated offline, then run live with the file: the zone shows in the status."""
    bag, vehicle, _, out = stiff_zone_calibrated
    params = params_from_dict({'calibration': str(out / 'calibration.yaml')})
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
    assert abs(start - STIFF_ZONE_M[0]) <= 10.0, zones
