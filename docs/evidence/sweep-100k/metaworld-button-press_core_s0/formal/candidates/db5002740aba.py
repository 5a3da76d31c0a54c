import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    first_obj_pos_to_target_pos_x_temperature = 0.3530
    first_obj_pos_to_target_pos_x_weight = 0.4999
    first_obj_pos_to_target_pos_x = first_obj_pos_to_target_pos_x_weight * np.exp(-np.abs(first_obj_pos[0] - target_pos[0]) / first_obj_pos_to_target_pos_x_temperature)
    action_effort_weight = 0.0763
    action_effort = -action_effort_weight * np.mean(np.square(action))
    total = first_obj_pos_to_target_pos_x + action_effort
    return total, {"first_obj_pos_to_target_pos_x": first_obj_pos_to_target_pos_x, "action_effort": action_effort}
