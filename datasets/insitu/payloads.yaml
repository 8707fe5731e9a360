# Payloads of the simulated in-situ log: label -> mass, URDF frame, COM offset in that frame
bottle: {mass_kg: 0.5, frame: r_hand, com_m: [0.0, 0.0, -0.05]}
dumbbell: {mass_kg: 1.0, frame: r_hand, com_m: [0.04, 0.0, 0.0]}
cuff: {mass_kg: 0.8, frame: r_forearm, com_m: [0.0, 0.0, 0.06]}
