import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    hand_pos_to_first_obj_pos_x_temperature = 0.0590
    hand_pos_to_first_obj_pos_x_weight = 0.0093
    hand_pos_to_first_obj_pos_x = hand_pos_to_first_obj_pos_x_weight * np.exp(-np.abs(hand_pos[0] - first_obj_pos[0]) / hand_pos_to_first_obj_pos_x_temperature)
    hand_pos_to_target_pos_temperature = 0.0761
    hand_pos_to_target_pos_weight = 0.1155
    hand_pos_to_target_pos = hand_pos_to_target_pos_weight * np.exp(-np.linalg.norm(hand_pos - target_pos) / hand_pos_to_target_pos_temperature)
    first_obj_pos_to_target_pos_x_temperature = 0.2683
    first_obj_pos_to_target_pos_x_weight = 0.2856
    first_obj_pos_to_target_pos_x = first_obj_pos_to_target_pos_x_weight * np.exp(-np.abs(first_obj_pos[0] - target_pos[0]) / first_obj_pos_to_target_pos_x_temperature)
    gripper_open_weight = 0.0894
    gripper_open = gripper_open_weight * np.clip(observation[3], 0.0, 1.0)
    total = hand_pos_to_first_obj_pos_x + hand_pos_to_target_pos + first_obj_pos_to_target_pos_x + gripper_open
    return total, {"hand_pos_to_first_obj_pos_x": hand_pos_to_first_obj_pos_x, "hand_pos_to_target_pos": hand_pos_to_target_pos, "first_obj_pos_to_target_pos_x": first_obj_pos_to_target_pos_x, "gripper_open": gripper_open}
