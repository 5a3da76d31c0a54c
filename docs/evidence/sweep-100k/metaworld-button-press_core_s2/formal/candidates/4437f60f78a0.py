import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    hand_pos_to_first_obj_pos_temperature = 0.1340
    hand_pos_to_first_obj_pos_weight = 0.0642
    hand_pos_to_first_obj_pos = hand_pos_to_first_obj_pos_weight * np.exp(-np.linalg.norm(hand_pos - first_obj_pos) / hand_pos_to_first_obj_pos_temperature)
    first_obj_pos_to_target_pos_temperature = 0.1757
    first_obj_pos_to_target_pos_weight = 0.2259
    first_obj_pos_to_target_pos = first_obj_pos_to_target_pos_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / first_obj_pos_to_target_pos_temperature)
    hand_pos_to_target_pos_temperature = 0.0448
    hand_pos_to_target_pos_weight = 0.0504
    hand_pos_to_target_pos = hand_pos_to_target_pos_weight * np.exp(-np.linalg.norm(hand_pos - target_pos) / hand_pos_to_target_pos_temperature)
    action_effort_weight = 0.2000
    action_effort = -action_effort_weight * np.mean(np.square(action))
    total = hand_pos_to_first_obj_pos + first_obj_pos_to_target_pos + hand_pos_to_target_pos + action_effort
    return total, {"hand_pos_to_first_obj_pos": hand_pos_to_first_obj_pos, "first_obj_pos_to_target_pos": first_obj_pos_to_target_pos, "hand_pos_to_target_pos": hand_pos_to_target_pos, "action_effort": action_effort}
