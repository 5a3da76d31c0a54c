import numpy as np


def reward_function(observation, action, target_pos):
    hand_pos = observation[0:3]
    hand_pos_to_target_pos_z_temperature = 0.1129
    hand_pos_to_target_pos_z_weight = 0.4999
    hand_pos_to_target_pos_z = hand_pos_to_target_pos_z_weight * np.exp(-np.abs(hand_pos[2] - target_pos[2]) / hand_pos_to_target_pos_z_temperature)
    total = hand_pos_to_target_pos_z
    return total, {"hand_pos_to_target_pos_z": hand_pos_to_target_pos_z}
