import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    first_obj_pos_to_target_pos_z_temperature = 0.0408
    first_obj_pos_to_target_pos_z_weight = 0.1963
    first_obj_pos_to_target_pos_z = first_obj_pos_to_target_pos_z_weight * np.exp(-np.abs(first_obj_pos[2] - target_pos[2]) / first_obj_pos_to_target_pos_z_temperature)
    action_effort_weight = 0.0936
    action_effort = -action_effort_weight * np.mean(np.square(action))
    total = first_obj_pos_to_target_pos_z + action_effort
    return total, {"first_obj_pos_to_target_pos_z": first_obj_pos_to_target_pos_z, "action_effort": action_effort}
