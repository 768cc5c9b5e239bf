# Tiny scenario for tests and smoke runs: the six-robot fleet, two parties of one order,
# every G1 on the shipped TAO-DA checkpoint. Budgets are the experts' measured durations
# with some slack (the scheduler times a task out at timeout_factor x budget).
name: smoke
seed: 7
trials: 2
control_dt: 0.05
tick_s: 0.5
trial_time_budget_s: 240.0
n_guests: 4
policies: {g1: dual_tower_tcp, courier: expert, arm: expert}
policy_latency_s: {dual_tower_tcp: 0.037}
robots:
  - {id: g1_0, type: g1}
  - {id: g1_1, type: g1}
  - {id: courier_0, type: courier}
  - {id: courier_1, type: courier}
  - {id: arm_0, type: arm}
  - {id: arm_1, type: arm}
service:
  stations: [entrance, table_0, table_1, pass_counter, kitchen_0, tea_bar, dish_return, dock_0, dock_1]
  tables: [table_0, table_1]
  capabilities:
    g1: [hand_to_courier, take_from_courier, steamer_delivery_left, wipe_table]
    courier: [guide_party, deliver_dishes]
    arm: [cook_dumplings]
  robots:
    - {id: g1_0, type: g1, home: pass_counter, speed_mps: 0.6}
    - {id: g1_1, type: g1, home: table_1, speed_mps: 0.6}
    - {id: courier_0, type: courier, home: dock_0, speed_mps: 1.0}
    - {id: courier_1, type: courier, home: dock_1, speed_mps: 1.0}
    - {id: arm_0, type: arm, home: kitchen_0, speed_mps: 0.0}
    - {id: arm_1, type: arm, home: tea_bar, speed_mps: 0.0}
  arrivals: {parties: 2, mean_interarrival_s: 10.0, first_arrival_s: 0.0, party_size: [1, 2]}
  handoff: {tau_pre: 0.7, tau_done: 0.8}
  faults: {timeout_factor: 2.0, max_retries: 1, heartbeat_timeout_s: 3.0, stall_s: 20.0}
  menu:
    - name: steamer_service
      nodes:
        - {id: guide, task: guide_party, station: entrance, dest: "{table}", budget_s: 20}
        - {id: order, wait_s: [2, 4], depends_on: [guide]}
        - {id: cook, task: cook_dumplings, station: kitchen_0, depends_on: [order], budget_s: 35}
        - {id: hand, task: hand_to_courier, station: pass_counter, depends_on: [cook], budget_s: 20}
        - {id: deliver, task: deliver_dishes, station: pass_counter, dest: "{table}", depends_on: [hand], budget_s: 15}
        - {id: take, task: take_from_courier, station: "{table}", depends_on: [deliver], budget_s: 20}
        - {id: serve, task: steamer_delivery_left, station: "{table}", depends_on: [take], budget_s: 20}
        - {id: eat, wait_s: [5, 10], depends_on: [serve]}
        - {id: wipe, task: wipe_table, station: "{table}", depends_on: [eat], budget_s: 15}
