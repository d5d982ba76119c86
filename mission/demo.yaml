# The demo mission: two trees 4 m apart, 8 m north of home, three fruits from each.
#
# Frames: positions are local NED from home (where the autopilot armed): metres north and
# east; altitudes are metres above home. Headings are degrees, 0 = north, 90 = east. The
# vehicle hovers `standoff_m` short of the tree's canopy face along its heading, facing it.
# Format: mission/README.md.

name: demo                      # in messages and logs
max_fruits: 6                   # fruits over the whole mission (0 = no limit)

stations:                       # trees, visited in this order
  - name: tree-1                # unique within the mission
    tree_ne_m: [8.0, 0.0]       # canopy face: north, east of home (m)
    heading_deg: 0              # facing north while harvesting
    altitude_m: 3.0             # above home (m); at least limits.min_altitude_m
    standoff_m: 0.9             # hover this far short of the canopy face (m): at (7.1, 0.0)
    max_fruits: 3               # from this tree (0 = no limit)
  - name: tree-2
    tree_ne_m: [8.0, 4.0]       # 4 m east of tree-1
    heading_deg: 0
    altitude_m: 3.0
    standoff_m: 0.9
    max_fruits: 3

limits:                         # the defaults, written out
  max_step_m: 1.0               # longest reposition step (m, 0.05..=5); AVO_STEP_MAX too, the smaller wins
  min_altitude_m: 1.5           # no station or reposition below this (m above home)
  hover_tolerance_m: 0.05       # hover drift that interrupts arm work (m, 0.01..=0.5); AVO_HOVER_TOL too, the smaller wins
  battery_reserve_pct: 35       # at or below this battery (%) the mission ends with its end action
  time_budget_s: 900            # from the start to the end action (s)
  max_attempts: 2               # harvest tries per fruit before it is skipped
  max_repositions: 3            # reposition steps towards one fruit before it is skipped as infeasible
  require_seen_stem: true       # harvest only fruit whose stem a look has seen
  canopy_clearance_m: 0.0       # no move takes the vehicle's centre nearer the canopy face (m, -1..=5)

end: land                       # after the last station or a budget: land | rtl | hold
