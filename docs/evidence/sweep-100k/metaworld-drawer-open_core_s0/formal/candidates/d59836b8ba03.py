import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    action_effort_weight = 0.1238
    action_effort = -action_effort_weight * np.mean(np.square(action))
    first_obj_pos_to_target_pos_z_temperature = 0.1439
    first_obj_pos_to_target_pos_z_weight = 0.2127
    first_obj_pos_to_target_pos_z = first_obj_pos_to_target_pos_z_weight * np.exp(-np.abs(first_obj_pos[2] - target_pos[2]) / first_obj_pos_to_target_pos_z_temperature)
    total = action_effort + first_obj_pos_to_target_pos_z
    return total, {"action_effort": action_effort, "first_obj_pos_to_target_pos_z": first_obj_pos_to_target_pos_z}
