import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    first_obj_pos_to_target_pos_temperature = 0.2341
    first_obj_pos_to_target_pos_weight = 0.4999
    first_obj_pos_to_target_pos = first_obj_pos_to_target_pos_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / first_obj_pos_to_target_pos_temperature)
    total = first_obj_pos_to_target_pos
    return total, {"first_obj_pos_to_target_pos": first_obj_pos_to_target_pos}
