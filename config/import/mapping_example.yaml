# Import mapping for `train-rough import FILE... --mapping M.yaml --vehicle V.yaml --out BAG`:
# which columns of the measurement files are what, in which unit. The contract is
# docs/interfaces.md, "Import mapping file"; a worked example is docs/import.md. Unknown keys
# and bad values are one-line errors naming this file and the key.
#
# This example: a CSV campaign at 2 kHz, a time column in ms, distance in km, speed in km/h,
# two accelerometers in g with gravity removed, one of them mounted upside down.
description: Line 4 campaign, coach 61-042, run 3     # optional free text
format: csv           # optional: csv, mat, hdf5 or parquet; default from the suffix
                      # (.csv .txt .tsv / .mat (v5 and v7.3) / .h5 .hdf5 .hdf / .parquet .pq)
# group: run          # .mat: the struct whose fields are the columns (default: the variables);
                      # HDF5: the group of 1-D datasets, or a compound dataset (a table)
csv:                  # CSV only; all optional
  delimiter: ','      # one character, or tab
  skip_rows: 0        # lines before the header row
  decimal: '.'        # or ',' (then the delimiter must be another one, e.g. ';')

# Time: a column (unit s, ms, us or ns) ...
time: {column: t_ms, unit: ms}
# ... or, when the files have none, the sampling rate (one of the two, not both):
# sampling_rate_hz: 2000.0
start_time_unix_s: 1718000000.0   # added to the time column (0: the column is Unix time)

# Odometry: distance (m or km) and/or speed (m/s or km/h), at least one. A missing speed is
# differentiated from the distance (central differences over the odometry rows), a missing
# distance integrated from the speed (trapezoidal, from 0).
distance: {column: dist_km, unit: km}
speed: {column: v_kmh, unit: km/h}
distance_restarts: false  # true: each file's distance starts again; it is shifted to go on
                          # from the previous file's (the gap bridged at the last speed)
odometry_rate_hz: 100.0   # /odom on every k-th row, k = round(rate / this), 50..200 Hz

gravity_included: false   # required. false: the columns have gravity removed; the import
                          # adds +9.80665 m/s^2 (the bag reads +g at rest, REP 145)

sensor:               # what is known about the sensors (optional; absent: process assumes
                      # its defaults and says so in summary.json)
  delay_s: 0.00052    # group delay of the anti-alias filter at low frequency (s)
  noise_std_mps2: 0.05   # white noise of one sample (m/s^2): the Imu covariance
  cutoff_hz: 800.0    # its -3 dB cut-off (Hz): the identifiable band ends at 0.8 of it
  anti_alias: Butterworth order 4 at 800 Hz   # the filter, in words

sensors:              # one entry per accelerometer column
  - column: acc_front_left   # the column's header (dataset / variable / field name)
    wheelset: 1              # the axle box: wheelset 1..4 and side left/right, whose sensor
    side: left               # name comes from the vehicle file (--vehicle) ...
    unit: g                  # g (9.80665 m/s^2) or m/s2
    scale: 1.0               # optional: calibration factor, value * scale (default 1)
    sign: 1                  # optional: -1 if the sensor axis points down (default 1)
  - column: acc_front_right
    name: axlebox_1_right    # ... or the bag's sensor name given directly
    unit: g
    sign: -1
