import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    hand_pos_to_first_obj_pos_x_temperature = 0.0456
    hand_pos_to_first_obj_pos_x_weight = 0.2538
    hand_pos_to_first_obj_pos_x = hand_pos_to_first_obj_pos_x_weight * np.exp(-np.abs(hand_pos[0] - first_obj_pos[0]) / hand_pos_to_first_obj_pos_x_temperature)
    hand_pos_to_target_pos_z_temperature = 0.0596
    hand_pos_to_target_pos_z_weight = 0.2460
    hand_pos_to_target_pos_z = hand_pos_to_target_pos_z_weight * np.exp(-np.abs(hand_pos[2] - target_pos[2]) / hand_pos_to_target_pos_z_temperature)
    total = hand_pos_to_first_obj_pos_x + hand_pos_to_target_pos_z
    return total, {"hand_pos_to_first_obj_pos_x": hand_pos_to_first_obj_pos_x, "hand_pos_to_target_pos_z": hand_pos_to_target_pos_z}
