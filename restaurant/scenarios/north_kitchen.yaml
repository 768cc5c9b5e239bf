# The default service on the second shipped floor plan (worlds.layout.north_kitchen_layout): three
# tables in other places, the kitchen along the north wall behind the pass, the dish return on the
# east wall, the docks in the south-east. Everything else is the default scenario's: six robots,
# the same menu (four parties for three tables: the fourth waits for a free table).
# Times are sim seconds; points are metres on this floor plan: station points are read from it
# at load time (see service.stations below).
name: north_kitchen
seed: 0
trials: 101                    # the paper ran 101 full-process trials
control_dt: 0.05               # 20 Hz control [s]
tick_s: 0.5                    # scheduler / bus tick [s sim]: robots run 10 control steps per tick
dispatcher: earliest_finish    # uses the progress robots publish to estimate when each is free
trial_time_budget_s: 1800.0    # an unfinished service fails after 30 min of sim time
n_guests: 8
record: false
layout: north_kitchen          # a shipped floor plan (worlds.layout.LAYOUTS), or a mapping of its parts
policies:                      # per robot type; a robot's own `policy` overrides it
  g1: dual_tower_tcp
  courier: expert
  arm: expert
policy_latency_s:              # modelled inference latency per policy [s sim]
  dual_tower_tcp: 0.037
  expert: 0.0
robots:
  - {id: g1_0, type: g1}
  - {id: g1_1, type: g1}
  - {id: courier_0, type: courier}
  - {id: courier_1, type: courier}
  - {id: arm_0, type: arm}
  - {id: arm_1, type: arm}
bus:
  zenoh_config: null           # null = in-process loopback peer, multicast scouting off
  barrier_timeout_s: 5.0       # bound of the deterministic tick barrier [s wall clock]; generous: a loaded
                               # machine must not turn a slow delivery into a lost message
service:
  # stations: omitted = every station of the floor plan at its working point (tables at
  # their service pose, counters at their approach point, docks at the dock pose), read
  # from the scenario's layout when the file is loaded.
  tables: [table_0, table_1, table_2]
  capabilities:
    g1: [steamer_delivery_left, steamer_delivery_right, bottle_grasping, fruit_grasping,
         tea_pouring, green_tea, black_tea, collaborative_tea, desktop_organization,
         take_from_courier, hand_to_courier, wipe_table, restock_cups]
    courier: [guide_party, deliver_dishes, deliver_drinks, return_dishes, dock_to_charge]
    arm: [cook_dumplings, brew_tea, plate_fruit, dispense_drink, load_dish_rack]
  robots:
    - {id: g1_0, type: g1, home: pass_counter, speed_mps: 0.6}
    - {id: g1_1, type: g1, home: table_1, speed_mps: 0.6}
    - {id: courier_0, type: courier, home: dock_0, speed_mps: 1.0}
    - {id: courier_1, type: courier, home: dock_1, speed_mps: 1.0}
    - {id: arm_0, type: arm, home: kitchen_0, speed_mps: 0.0}   # fixed: works at home only
    - {id: arm_1, type: arm, home: tea_bar, speed_mps: 0.0}
  # Four parties, one of each order (order_mix: cycle): every trial covers all 23 task types;
  # with three tables the fourth party waits until one is free.
  arrivals: {parties: 4, mean_interarrival_s: 120.0, first_arrival_s: 0.0, party_size: [1, 4], order_mix: cycle}
  # tau_done: a claim is accepted at this progress; TAO-DA's progress head ends demonstrations
  # near 1 but reads low when its rollout stalls (see README, "Full-service trials").
  handoff: {tau_pre: 0.7, tau_done: 0.9}
  faults:
    timeout_factor: 2.0
    max_retries: 2
    heartbeat_timeout_s: 3.0
    stall_s: 10.0
    resend_s: 1.0
    watchdog_s: 0.5
    max_queue: 1
  menu:
    - name: dumplings_and_tea
      weight: 2.0
      nodes:
        - {id: guide, task: guide_party, station: entrance, dest: "{table}", budget_s: 30}
        - {id: order, wait_s: [20, 40], depends_on: [guide]}
        - {id: cook, task: cook_dumplings, station: kitchen_0, depends_on: [order], budget_s: 40}
        - {id: hand, task: hand_to_courier, station: pass_counter, depends_on: [cook], budget_s: 20}
        - {id: deliver, task: deliver_dishes, station: pass_counter, dest: "{table}", depends_on: [hand], budget_s: 30}
        - {id: take, task: take_from_courier, station: "{table}", depends_on: [deliver], budget_s: 15}
        - {id: serve, task: steamer_delivery_left, station: "{table}", depends_on: [take], budget_s: 20}
        - {id: brew, task: brew_tea, station: tea_bar, depends_on: [order], budget_s: 30}
        - {id: drinks, task: deliver_drinks, station: tea_bar, dest: "{table}", depends_on: [brew], budget_s: 30}
        - {id: pour, task: tea_pouring, station: "{table}", depends_on: [drinks, serve], budget_s: 25}
        - {id: eat, wait_s: [120, 240], depends_on: [pour]}
        - {id: clear, task: desktop_organization, station: "{table}", depends_on: [eat], budget_s: 25}
        - {id: wipe, task: wipe_table, station: "{table}", depends_on: [clear], budget_s: 20}
        - {id: return, task: return_dishes, station: "{table}", dest: dish_return, depends_on: [clear], budget_s: 30}
    - name: fruit_and_green_tea
      weight: 1.0
      nodes:
        - {id: guide, task: guide_party, station: entrance, dest: "{table}", budget_s: 30}
        - {id: order, wait_s: [15, 30], depends_on: [guide]}
        - {id: plate, task: plate_fruit, station: kitchen_0, depends_on: [order], budget_s: 25}
        - {id: hand, task: hand_to_courier, station: pass_counter, depends_on: [plate], budget_s: 20}
        - {id: deliver, task: deliver_dishes, station: pass_counter, dest: "{table}", depends_on: [hand], budget_s: 30}
        - {id: take, task: take_from_courier, station: "{table}", depends_on: [deliver], budget_s: 15}
        - {id: serve, task: fruit_grasping, station: "{table}", depends_on: [take], budget_s: 20}
        - {id: tea, task: green_tea, station: "{table}", depends_on: [order], budget_s: 30}
        - {id: eat, wait_s: [90, 180], depends_on: [serve, tea]}
        - {id: wipe, task: wipe_table, station: "{table}", depends_on: [eat], budget_s: 20}
        - {id: return, task: return_dishes, station: "{table}", dest: dish_return, depends_on: [eat], budget_s: 30}
    - name: steamer_and_black_tea
      weight: 1.0
      nodes:
        - {id: guide, task: guide_party, station: entrance, dest: "{table}", budget_s: 30}
        - {id: order, wait_s: [20, 40], depends_on: [guide]}
        - {id: cook, task: cook_dumplings, station: kitchen_0, depends_on: [order], budget_s: 40}
        - {id: hand, task: hand_to_courier, station: pass_counter, depends_on: [cook], budget_s: 20}
        - {id: deliver, task: deliver_dishes, station: pass_counter, dest: "{table}", depends_on: [hand], budget_s: 30}
        - {id: take, task: take_from_courier, station: "{table}", depends_on: [deliver], budget_s: 15}
        - {id: serve, task: steamer_delivery_right, station: "{table}", depends_on: [take], budget_s: 20}
        - {id: tea, task: black_tea, station: "{table}", depends_on: [order], budget_s: 30}
        - {id: pour, task: collaborative_tea, station: "{table}", depends_on: [tea, serve], budget_s: 30}
        - {id: eat, wait_s: [120, 240], depends_on: [pour]}
        - {id: clear, task: desktop_organization, station: "{table}", depends_on: [eat], budget_s: 25}
        - {id: return, task: return_dishes, station: "{table}", dest: dish_return, depends_on: [clear], budget_s: 30}
        - {id: rack, task: load_dish_rack, station: kitchen_0, depends_on: [return], budget_s: 30}
    - name: bottled_drinks
      weight: 1.0
      nodes:
        - {id: guide, task: guide_party, station: entrance, dest: "{table}", budget_s: 30}
        - {id: order, wait_s: [10, 20], depends_on: [guide]}
        - {id: dispense, task: dispense_drink, station: tea_bar, depends_on: [order], budget_s: 20}
        - {id: drinks, task: deliver_drinks, station: tea_bar, dest: "{table}", depends_on: [dispense], budget_s: 30}
        - {id: bottle, task: bottle_grasping, station: "{table}", depends_on: [drinks], budget_s: 20}
        - {id: drink, wait_s: [60, 120], depends_on: [bottle]}
        - {id: clear, task: desktop_organization, station: "{table}", depends_on: [drink], budget_s: 25}
        - {id: restock, task: restock_cups, station: tea_bar, depends_on: [drink], budget_s: 25}
        - {id: return, task: return_dishes, station: "{table}", dest: dish_return, depends_on: [clear], budget_s: 30}
        - {id: charge, task: dock_to_charge, station: dish_return, dest: dock_2, depends_on: [return], budget_s: 40}
