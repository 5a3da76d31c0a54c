import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    hand_pos_to_first_obj_pos_z_temperature = 0.3799
    hand_pos_to_first_obj_pos_z_weight = 0.0595
    hand_pos_to_first_obj_pos_z = hand_pos_to_first_obj_pos_z_weight * np.exp(-np.abs(hand_pos[2] - first_obj_pos[2]) / hand_pos_to_first_obj_pos_z_temperature)
    gripper_open_weight = 0.4403
    gripper_open = gripper_open_weight * np.clip(observation[3], 0.0, 1.0)
    total = hand_pos_to_first_obj_pos_z + gripper_open
    return total, {"hand_pos_to_first_obj_pos_z": hand_pos_to_first_obj_pos_z, "gripper_open": gripper_open}
