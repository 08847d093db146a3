# The Manchester benchmark passenger coach (Iwnicki, S. (ed.), "The Manchester Benchmarks
# for Rail Vehicle Simulation", Vehicle System Dynamics 30 (1998), vehicle 1), reduced to
# its vertical plane: bounce, pitch and roll of the bodies. Values marked [benchmark] are
# from that paper; the others are chosen as noted, since the benchmark lumps or omits them.
name: Manchester benchmark coach, 8 axle-box sensors

car_body:
  mass_kg: 32000                 # [benchmark]
  pitch_inertia_kgm2: 1.97e6     # [benchmark] Iyy
  roll_inertia_kgm2: 5.68e4      # [benchmark] Ixx

bogie:                           # each of the two bogie frames
  mass_kg: 2615                  # [benchmark]
  pitch_inertia_kgm2: 1476       # [benchmark] Iyy
  roll_inertia_kgm2: 1722        # [benchmark] Ixx

wheelset:                        # each of the four; the axle boxes are separate bodies below
  mass_kg: 1813                  # [benchmark]
  roll_inertia_kgm2: 1120        # [benchmark] Ixx

axle_box:                        # each of the eight
  mass_kg: 100                   # chosen: a cast axle-box housing with the bearing outer ring

secondary_suspension:            # per side of each bogie, between bogie frame and car body
  stiffness_n_per_m: 0.43e6      # [benchmark] vertical, per side
  damping_ns_per_m: 20.0e3       # [benchmark] vertical, per side
  half_lateral_spacing_m: 1.0    # chosen: about the air-spring half-spacing of such coaches

primary_suspension:              # per axle box, between axle box and bogie frame
  stiffness_n_per_m: 1.22e6      # [benchmark] vertical, per axle box
  damping_ns_per_m: 4.0e3        # [benchmark] vertical, per axle box
  half_lateral_spacing_m: 1.0    # chosen: axle-box centres about 2 m apart (standard gauge axle)

bearing:                         # per axle box, between axle box and wheelset axle
  stiffness_n_per_m: 1.0e9       # chosen: radial stiffness of a tapered-roller axle bearing
  damping_ns_per_m: 2.0e4        # chosen: about 3 % of critical for the axle-box-on-bearing mode

contact:
  hertz_constant_n_per_m1p5: 8.6e10  # chosen: 0.46 m wheel on a UIC60 rail head (Hertz)
  half_gauge_m: 0.75                 # [benchmark] lateral half-distance of the contact points
  wheel_radius_m: 0.46               # [benchmark] nominal rolling radius
  damping_ns_per_m: 4.2e4            # chosen: contact zone + rail under the wheel on rigid track,
                                     # about 2 % of critical for the wheelset-on-contact mode
  # static_wheel_load_n: omitted, so it follows from the masses and g (about 55.5 kN)

geometry:
  # Along the vehicle from the odometry reference point (the car-body centre), positive forward.
  wheelset_offsets_m: [10.78, 8.22, -8.22, -10.78]  # [benchmark] 9.5 m +- 1.28 m
  bogie_offsets_m: [9.5, -9.5]                      # [benchmark] bogie-centre half-distance 9.5 m

sensors:                          # all eight axle boxes
  - {name: axlebox_1_left, wheelset: 1, side: left}
  - {name: axlebox_1_right, wheelset: 1, side: right}
  - {name: axlebox_2_left, wheelset: 2, side: left}
  - {name: axlebox_2_right, wheelset: 2, side: right}
  - {name: axlebox_3_left, wheelset: 3, side: left}
  - {name: axlebox_3_right, wheelset: 3, side: right}
  - {name: axlebox_4_left, wheelset: 4, side: left}
  - {name: axlebox_4_right, wheelset: 4, side: right}
