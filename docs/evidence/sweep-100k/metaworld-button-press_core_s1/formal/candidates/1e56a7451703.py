import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    hand_pos_to_first_obj_pos_z_temperature = 0.1122
    hand_pos_to_first_obj_pos_z_weight = 0.0151
    hand_pos_to_first_obj_pos_z = hand_pos_to_first_obj_pos_z_weight * np.exp(-np.abs(hand_pos[2] - first_obj_pos[2]) / hand_pos_to_first_obj_pos_z_temperature)
    first_obj_pos_to_target_pos_y_temperature = 0.0523
    first_obj_pos_to_target_pos_y_weight = 0.3444
    first_obj_pos_to_target_pos_y = first_obj_pos_to_target_pos_y_weight * np.exp(-np.abs(first_obj_pos[1] - target_pos[1]) / first_obj_pos_to_target_pos_y_temperature)
    total = hand_pos_to_first_obj_pos_z + first_obj_pos_to_target_pos_y
    return total, {"hand_pos_to_first_obj_pos_z": hand_pos_to_first_obj_pos_z, "first_obj_pos_to_target_pos_y": first_obj_pos_to_target_pos_y}
