# Example service for the scheduler (default fleet: six robots of three types).
# The restaurant's scenario files feed the same structure; every key is documented in
# scheduler/config.py. Times are sim seconds, points are metres on the floor plan.
stations:
  entrance: [0.0, 0.0]
  table_0: [3.0, 2.0]
  table_1: [3.0, 4.5]
  table_2: [6.0, 2.0]
  table_3: [6.0, 4.5]
  tea_bar: [1.0, 6.5]
  kitchen_0: [9.5, 1.0]
  kitchen_1: [9.5, 3.0]
  pass_counter: [8.0, 5.0]
  dish_return: [9.5, 6.5]
  dock_0: [0.0, 8.0]
  dock_1: [1.5, 8.0]
tables: [table_0, table_1, table_2, table_3]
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
arrivals: {parties: 20, mean_interarrival_s: 150.0, first_arrival_s: 0.0, party_size: [1, 4]}
handoff: {tau_pre: 0.7, tau_done: 0.95}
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
      - {id: tea, task: green_tea, station: "{table}", depends_on: [order], budget_s: 30}
      - {id: eat, wait_s: [90, 180], depends_on: [take, tea]}
      - {id: wipe, task: wipe_table, station: "{table}", depends_on: [eat], budget_s: 20}
      - {id: return, task: return_dishes, station: "{table}", dest: dish_return, depends_on: [eat], budget_s: 30}
