import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    first_obj_pos_to_target_pos_y_temperature = 0.0793
    first_obj_pos_to_target_pos_y_weight = 0.0065
    first_obj_pos_to_target_pos_y = first_obj_pos_to_target_pos_y_weight * np.exp(-np.abs(first_obj_pos[1] - target_pos[1]) / first_obj_pos_to_target_pos_y_temperature)
    hand_pos_to_target_pos_temperature = 0.4226
    hand_pos_to_target_pos_weight = 0.2291
    hand_pos_to_target_pos = hand_pos_to_target_pos_weight * np.exp(-np.linalg.norm(hand_pos - target_pos) / hand_pos_to_target_pos_temperature)
    action_effort_weight = 0.0745
    action_effort = -action_effort_weight * np.mean(np.square(action))
    hand_pos_to_first_obj_pos_temperature = 0.1167
    hand_pos_to_first_obj_pos_weight = 0.2642
    hand_pos_to_first_obj_pos = hand_pos_to_first_obj_pos_weight * np.exp(-np.linalg.norm(hand_pos - first_obj_pos) / hand_pos_to_first_obj_pos_temperature)
    total = first_obj_pos_to_target_pos_y + hand_pos_to_target_pos + action_effort + hand_pos_to_first_obj_pos
    return total, {"first_obj_pos_to_target_pos_y": first_obj_pos_to_target_pos_y, "hand_pos_to_target_pos": hand_pos_to_target_pos, "action_effort": action_effort, "hand_pos_to_first_obj_pos": hand_pos_to_first_obj_pos}
