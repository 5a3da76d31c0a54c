import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    hand_pos_to_first_obj_pos_temperature = 0.0526
    hand_pos_to_first_obj_pos_weight = 0.2158
    hand_pos_to_first_obj_pos = hand_pos_to_first_obj_pos_weight * np.exp(-np.linalg.norm(hand_pos - first_obj_pos) / hand_pos_to_first_obj_pos_temperature)
    gripper_open_weight = 0.2840
    gripper_open = gripper_open_weight * np.clip(observation[3], 0.0, 1.0)
    total = hand_pos_to_first_obj_pos + gripper_open
    return total, {"hand_pos_to_first_obj_pos": hand_pos_to_first_obj_pos, "gripper_open": gripper_open}
