import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    hand_pos_to_first_obj_pos_temperature = 0.1364
    hand_pos_to_first_obj_pos_weight = 0.1868
    hand_pos_to_first_obj_pos = hand_pos_to_first_obj_pos_weight * np.exp(-np.linalg.norm(hand_pos - first_obj_pos) / hand_pos_to_first_obj_pos_temperature)
    hand_pos_to_target_pos_temperature = 0.0502
    hand_pos_to_target_pos_weight = 0.0013
    hand_pos_to_target_pos = hand_pos_to_target_pos_weight * np.exp(-np.linalg.norm(hand_pos - target_pos) / hand_pos_to_target_pos_temperature)
    gripper_open_weight = 0.0429
    gripper_open = gripper_open_weight * np.clip(observation[3], 0.0, 1.0)
    first_obj_pos_to_target_pos_temperature = 0.0590
    first_obj_pos_to_target_pos_weight = 0.0988
    first_obj_pos_to_target_pos = first_obj_pos_to_target_pos_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / first_obj_pos_to_target_pos_temperature)
    total = hand_pos_to_first_obj_pos + hand_pos_to_target_pos + gripper_open + first_obj_pos_to_target_pos
    return total, {"hand_pos_to_first_obj_pos": hand_pos_to_first_obj_pos, "hand_pos_to_target_pos": hand_pos_to_target_pos, "gripper_open": gripper_open, "first_obj_pos_to_target_pos": first_obj_pos_to_target_pos}
