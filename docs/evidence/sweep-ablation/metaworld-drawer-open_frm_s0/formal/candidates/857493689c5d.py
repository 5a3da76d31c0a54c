import numpy as np


def reward_function(observation, action, target_pos):
    # the task, as read: drawer_handle to target
    first_obj_pos = observation[4:7]  # drawer handle
    drawer_handle_to_target_temperature = 0.1
    drawer_handle_to_target_weight = 0.9999
    drawer_handle_to_target = drawer_handle_to_target_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / drawer_handle_to_target_temperature)
    total = drawer_handle_to_target
    return total, {"drawer_handle_to_target": drawer_handle_to_target}
