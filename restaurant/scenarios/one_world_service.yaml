# one_world_service (issue 11, under way): one_world_guided and every order whose tasks bind to the one world
# so far; it grows toward the default menu as its tasks bind. Now a fourth order: the party's tea, which a G1
# pours at the tea bar from the teapot into the cup the opening set out at its spout (tea_pouring; the pot holds
# tea from opening: brew_tea is not on the menu, README "Tea at the bar"), and a G1 wipes its table after; the first
# party's table is cleared into the bussing bin after its meal (desktop_organization).
# The one-world trial: the six-robot fleet in ONE MuJoCo restaurant from
# opening to close. The robots drive between stations in it and every task starts from the world as
# the previous ones left it: the steamer arm_0 cooks for a party is the one a G1 sets on a courier's
# tray at kitchen 0 and the courier carries to the party's table, then to the dish return, and a G1
# wipes the table after. A courier guides each party in from the entrance.
# The menu holds only the tasks whose experts bind to a shared world (restaurant/world_trial.py,
# WORLD_TASKS); the G1s run their experts. The guests come in when their party is seated, sit at its
# table, get up when their meal is over and walk out (restaurant/diners.py); the robots keep clear of them.
name: one_world_service
seed: 0
trials: 101
control_dt: 0.05
tick_s: 0.5
trial_time_budget_s: 900.0
world: true
n_guests: 16                   # guest bodies: four parties of up to four
policies: {g1: expert, courier: expert, arm: expert}
robots:
  - {id: g1_0, type: g1}
  - {id: g1_1, type: g1}
  - {id: courier_0, type: courier}
  - {id: courier_1, type: courier}
  - {id: arm_0, type: arm}
  - {id: arm_1, type: arm}
service:
  tables: [table_0, table_1, table_2, table_3]
  capabilities:
    g1: [hand_to_courier, steamer_delivery_left, steamer_delivery_right, wipe_table, restock_cups, tea_pouring, green_tea, black_tea,
         fruit_grasping, bottle_grasping, desktop_organization]
    courier: [guide_party, deliver_dishes, return_dishes, dock_to_charge]
    arm: [cook_dumplings, dispense_drink]
  robots:
    - {id: g1_0, type: g1, home: pass_counter, speed_mps: 0.4}
    - {id: g1_1, type: g1, home: table_1, speed_mps: 0.4}
    - {id: courier_0, type: courier, home: dock_0, speed_mps: 0.6}
    - {id: courier_1, type: courier, home: dock_1, speed_mps: 0.6}
    - {id: arm_0, type: arm, home: kitchen_0, speed_mps: 0.0}
    - {id: arm_1, type: arm, home: tea_bar, speed_mps: 0.0}
  # Four parties, one of each order (cycled): two dumplings orders (two kitchen steamers; the first party's table
  # cleared after, the last one's wiped), one served from the pass, one tea.
  arrivals: {parties: 4, mean_interarrival_s: 60.0, first_arrival_s: 0.0, party_size: [1, 4], order_mix: cycle}
  handoff: {tau_pre: 0.7, tau_done: 0.9}
  # stall_s above traffic.GIVE_UP_S (20 s): a robot held up that long reports its failed drive itself.
  faults: {timeout_factor: 2.0, max_retries: 2, heartbeat_timeout_s: 3.0, stall_s: 30.0}
  menu:
    # The first party (seated at table 0, restaurant.world.CLEAR_TABLE: the scheduler seats parties in arrival order)
    # has its table cleared after the meal: a G1 puts what its guests left at the serving end (a cup and a bottle,
    # set out there by the opening) into the bussing bin. The bin then stands on the wipe strip: no wipe after it.
    - name: dumplings_and_clear
      nodes:
        - {id: guide, task: guide_party, station: entrance, dest: "{table}", budget_s: 60}
        - {id: order, wait_s: [10, 20], depends_on: [guide]}
        - {id: cook, task: cook_dumplings, station: kitchen_0, depends_on: [order], budget_s: 60}
        - {id: hand, task: hand_to_courier, station: kitchen_0, depends_on: [cook], budget_s: 40}
        - {id: deliver, task: deliver_dishes, station: kitchen_0, dest: "{table}", depends_on: [hand], budget_s: 40, meet: true}
        - {id: eat, wait_s: [30, 60], depends_on: [deliver]}
        - {id: return, task: return_dishes, station: "{table}", dest: dish_return, depends_on: [eat], budget_s: 60, same_robot_as: deliver}
        - {id: clear, task: desktop_organization, station: "{table}", depends_on: [return], budget_s: 60}
    - name: pass_steamer_and_drink
      nodes:
        - {id: guide, task: guide_party, station: entrance, dest: "{table}", budget_s: 60}
        - {id: order, wait_s: [10, 20], depends_on: [guide]}
        - {id: serve, task: steamer_delivery_right, station: pass_counter, dest: "{table}", depends_on: [order], budget_s: 60}
        - {id: drink, task: dispense_drink, station: tea_bar, depends_on: [order], budget_s: 30}
        # A G1 brings the black tea canister to the teapot and holds it there (then puts it back where it took it).
        - {id: tea, task: black_tea, station: tea_bar, depends_on: [order], budget_s: 40}
        # A G1 takes the clean cup the opening set out at the tea bar's end to the pass counter (as in one_world).
        - {id: restock, task: restock_cups, station: tea_bar, depends_on: [drink], budget_s: 40}
        # Then a G1 lifts the bar's bottle the drink was poured from (and puts it back where it took it).
        - {id: bottle, task: bottle_grasping, station: tea_bar, depends_on: [restock], budget_s: 40}
        - {id: eat, wait_s: [30, 60], depends_on: [serve, drink, tea, bottle]}
        - {id: charge, task: dock_to_charge, station: dish_return, dest: dock_2, depends_on: [eat], budget_s: 60}
    - name: tea
      nodes:
        - {id: guide, task: guide_party, station: entrance, dest: "{table}", budget_s: 60}
        - {id: order, wait_s: [10, 20], depends_on: [guide]}
        # A G1 brings the green tea canister to the teapot and holds it there (then puts it back where it took it),
        # then a G1 pours the party's tea at the tea bar (delivering a drink does not bind yet: it stays at the bar).
        - {id: tea, task: green_tea, station: tea_bar, depends_on: [order], budget_s: 40}
        - {id: pour, task: tea_pouring, station: tea_bar, depends_on: [tea], budget_s: 60}
        # Meanwhile a G1 plates a fruit for the party at kitchen 1 (the plate and fruits the opening set out there).
        - {id: fruit, task: fruit_grasping, station: kitchen_1, depends_on: [order], budget_s: 40}
        - {id: eat, wait_s: [30, 60], depends_on: [pour, fruit]}
        - {id: wipe, task: wipe_table, station: "{table}", depends_on: [eat], budget_s: 40}
    - name: dumplings
      nodes:
        # A courier leads the party in from the entrance; its guests walk behind it and sit.
        - {id: guide, task: guide_party, station: entrance, dest: "{table}", budget_s: 60}
        - {id: order, wait_s: [10, 20], depends_on: [guide]}
        - {id: cook, task: cook_dumplings, station: kitchen_0, depends_on: [order], budget_s: 60}
        # The courier must stand beside the G1 before the G1 hands over: it is sent when the hand-off starts.
        - {id: hand, task: hand_to_courier, station: kitchen_0, depends_on: [cook], budget_s: 40}
        - {id: deliver, task: deliver_dishes, station: kitchen_0, dest: "{table}", depends_on: [hand], budget_s: 40, meet: true}
        - {id: eat, wait_s: [30, 60], depends_on: [deliver]}
        # Until a G1 takes the steamer off the tray at the table (take_from_courier is not bound yet), the
        # guests are served from the tray and the courier takes it back from there: the courier that delivered
        # (same_robot_as): it keeps the load (it waits at its park meanwhile) and takes no other work.
        - {id: return, task: return_dishes, station: "{table}", dest: dish_return, depends_on: [eat], budget_s: 60, same_robot_as: deliver}
        - {id: wipe, task: wipe_table, station: "{table}", depends_on: [return], budget_s: 40}
