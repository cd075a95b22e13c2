# ChArUco board for the intrinsics calibration (tentacle-vision-calibrate intrinsics).
# Print it with: tentacle-vision-render charuco --output board.png (check the printed square size).
squares_x: 7
squares_y: 5
square_length: 0.04     # m, side of a chessboard square as printed
marker_length: 0.03     # m, side of an ArUco marker as printed
dictionary: DICT_5X5_100
