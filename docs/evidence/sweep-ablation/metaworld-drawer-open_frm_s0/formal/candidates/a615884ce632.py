import numpy as np


def reward_function(observation, action, target_pos):
    # the task, as read: drawer_handle to target
    hand_pos = observation[0:3]  # hand
    first_obj_pos = observation[4:7]  # drawer handle
    hand_to_drawer_handle_temperature = 0.1
    hand_to_drawer_handle_weight = 0.2856
    hand_to_drawer_handle = hand_to_drawer_handle_weight * np.exp(-np.linalg.norm(hand_pos - first_obj_pos) / hand_to_drawer_handle_temperature)
    drawer_handle_to_target_horizontal_temperature = 0.1
    drawer_handle_to_target_horizontal_weight = 0.7142
    drawer_handle_to_target_horizontal = drawer_handle_to_target_horizontal_weight * np.exp(-np.linalg.norm(first_obj_pos[0:2] - target_pos[0:2]) / drawer_handle_to_target_horizontal_temperature)
    total = hand_to_drawer_handle + drawer_handle_to_target_horizontal
    return total, {"hand_to_drawer_handle": hand_to_drawer_handle, "drawer_handle_to_target_horizontal": drawer_handle_to_target_horizontal}
