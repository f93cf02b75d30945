# A locctl apply file: one tenant, one site with its map, and its devices.
#   locctl --server HOST:PORT --key KEY apply deploy/examples/warehouse.yaml
# Applying is idempotent: re-running it replaces the map and updates changed devices.
# Format: docs/clients.md ("The apply file"). Units: metres, radians, dBm.
tenants:
  - id: acme                       # created if missing (needs the global admin key)
    display_name: ACME Logistics

sites:
  - name: tenants/acme/sites/dortmund   # or:  tenant: acme  +  id: dortmund
    display_name: Dortmund, hall 3
    map:
      tag_grids:                   # tag (r, c) at origin + (c, r) * pitch, id "T<r>-<c>"
        - {id_prefix: T, origin: [0, 0], pitch: 0.5, rows: 61, cols: 81, sigma: 0.003}
      tags:                        # explicit tags (override a grid tag with the same id)
        - {id: E0040100AB12CD34, x: 40.25, y: 0.75}
      removed_tags: [T10-10, T10-11]   # broken grid tags
      access_points:               # RSSI = a_dbm - 10 n log10(d), variance r_db2
        - {id: "02:00:00:00:00:01", x: 2, y: 2, a_dbm: -40, n: 3.69, r_db2: 1.0}
        - {id: "02:00:00:00:00:02", x: 20, y: 2, a_dbm: -40, n: 3.69, r_db2: 1.0}
        - {id: "02:00:00:00:00:03", x: 38, y: 2, a_dbm: -40, n: 3.69, r_db2: 1.0}
        - {id: "02:00:00:00:00:04", x: 2, y: 28, a_dbm: -40, n: 3.69, r_db2: 1.0}
        - {id: "02:00:00:00:00:05", x: 20, y: 28, a_dbm: -40, n: 3.69, r_db2: 1.0}
        - {id: "02:00:00:00:00:06", x: 38, y: 28, a_dbm: -40, n: 3.69, r_db2: 1.0}
      storage_areas:               # aisles; constrained: vx (aisle along y) or vy (along x)
        - {id: aisle-1, xmin: 10, xmax: 13, ymin: 5, ymax: 25, constrained: vx, sigma: 1.0}
        - {id: aisle-2, xmin: 18, xmax: 21, ymin: 5, ymax: 25, constrained: vx, sigma: 1.0}
      zones:                       # polygons for enter/exit events
        - id: dock
          display_name: Loading dock
          polygon: [[0, 0], [6, 0], [6, 30], [0, 30]]
        - id: charging
          polygon: [[34, 0], [40, 0], [40, 4], [34, 4]]
    devices:
      - id: agv-1
        kind: vehicle
        display_name: AGV 1
        filter: cekf_mh            # cekf_mh (default) | cekf | cekf_pass | qekf | pf:N | odometry
        rfid_reader:
          antenna: [0, 0, 0]       # x_A, y_A (m), phi (rad) in the vehicle frame
          shape: circle            # circle (radius) | rectangle (width, height)
          radius: 0.1
          measurement_covariance: [6.67e-6, 0, 0, 6.67e-6]
        odometry_noise:
          alpha: [0.02, 0.005, 0.005, 0,   0.005, 0.02, 0.005, 0,   0.003, 0.003, 0.02, 0]
      - id: agv-2
        kind: vehicle
        filter: {kind: pf, particles: 500, seed: 7}
      - id: hh-1
        kind: handheld
        display_name: Scanner 1
        filter: ekf_wifi           # ekf_wifi (speed constraint on) | ekf_wifi:unconstrained
        imu_noise:
          p_diag: [9.424e-8, 9.424e-8, 0.247e-8]
          nominal_dt: 0.1
