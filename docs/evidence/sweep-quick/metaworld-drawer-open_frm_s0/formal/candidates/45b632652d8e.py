import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    first_obj_pos_to_target_pos_z_temperature = 0.0926
    first_obj_pos_to_target_pos_z_weight = 0.2101
    first_obj_pos_to_target_pos_z = first_obj_pos_to_target_pos_z_weight * np.exp(-np.abs(first_obj_pos[2] - target_pos[2]) / first_obj_pos_to_target_pos_z_temperature)
    hand_pos_to_target_pos_z_temperature = 0.1473
    hand_pos_to_target_pos_z_weight = 0.1783
    hand_pos_to_target_pos_z = hand_pos_to_target_pos_z_weight * np.exp(-np.abs(hand_pos[2] - target_pos[2]) / hand_pos_to_target_pos_z_temperature)
    hand_pos_to_first_obj_pos_temperature = 0.0218
    hand_pos_to_first_obj_pos_weight = 0.0330
    hand_pos_to_first_obj_pos = hand_pos_to_first_obj_pos_weight * np.exp(-np.linalg.norm(hand_pos - first_obj_pos) / hand_pos_to_first_obj_pos_temperature)
    gripper_open_weight = 0.0783
    gripper_open = gripper_open_weight * np.clip(observation[3], 0.0, 1.0)
    total = first_obj_pos_to_target_pos_z + hand_pos_to_target_pos_z + hand_pos_to_first_obj_pos + gripper_open
    return total, {"first_obj_pos_to_target_pos_z": first_obj_pos_to_target_pos_z, "hand_pos_to_target_pos_z": hand_pos_to_target_pos_z, "hand_pos_to_first_obj_pos": hand_pos_to_first_obj_pos, "gripper_open": gripper_open}
