import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    first_obj_pos_to_target_pos_y_temperature = 0.1136
    first_obj_pos_to_target_pos_y_weight = 0.4999
    first_obj_pos_to_target_pos_y = first_obj_pos_to_target_pos_y_weight * np.exp(-np.abs(first_obj_pos[1] - target_pos[1]) / first_obj_pos_to_target_pos_y_temperature)
    total = first_obj_pos_to_target_pos_y
    return total, {"first_obj_pos_to_target_pos_y": first_obj_pos_to_target_pos_y}
