import numpy as np


def reward_function(observation, action, target_pos):
    hand_pos = observation[0:3]
    hand_pos_to_target_pos_z_temperature = 0.1674
    hand_pos_to_target_pos_z_weight = 0.2088
    hand_pos_to_target_pos_z = hand_pos_to_target_pos_z_weight * np.exp(-np.abs(hand_pos[2] - target_pos[2]) / hand_pos_to_target_pos_z_temperature)
    gripper_open_weight = 0.2911
    gripper_open = gripper_open_weight * np.clip(observation[3], 0.0, 1.0)
    total = hand_pos_to_target_pos_z + gripper_open
    return total, {"hand_pos_to_target_pos_z": hand_pos_to_target_pos_z, "gripper_open": gripper_open}
