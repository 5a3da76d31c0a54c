import numpy as np


def reward_function(observation, action, target_pos):
    # the task, as read: drawer_handle to target
    hand_pos = observation[0:3]  # hand
    first_obj_pos = observation[4:7]  # drawer handle
    hand_to_drawer_handle_temperature = 6.4
    hand_to_drawer_handle_weight = 0.1666
    hand_to_drawer_handle = hand_to_drawer_handle_weight * np.exp(-np.linalg.norm(hand_pos - first_obj_pos) / hand_to_drawer_handle_temperature)
    drawer_handle_to_target_temperature = 19.2
    drawer_handle_to_target_weight = 0.8332
    drawer_handle_to_target = drawer_handle_to_target_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / drawer_handle_to_target_temperature)
    total = hand_to_drawer_handle + drawer_handle_to_target
    return total, {"hand_to_drawer_handle": hand_to_drawer_handle, "drawer_handle_to_target": drawer_handle_to_target}
