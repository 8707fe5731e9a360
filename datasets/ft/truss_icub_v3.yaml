# iCub workbench calibration cross "V3" (iCub tools): the 24 load cases of thesis table 5.1.
# Masses m1 = 5.2 kg and m2 = 25.2 kg; lever arms a = 0.1475 m (weights on the cross arms,
# pulling along z), b = 0.140 m (in-plane arms), c = 0.185 m (height of the central hook),
# d = 0.005 m (height of the in-plane hooks). Directions and points are in the sensor frame.
# Cases 19-24 (the 25.2 kg in-plane loads) are down-weighted to 0.3 as in the public iCub
# calibration tool's weighted least squares.
g: 9.81
cases:
  - {name: "1", mass_kg: 5.2, direction: [0, 0, 1], point_m: [0, -0.1475, 0]}
  - {name: "2", mass_kg: 5.2, direction: [0, 0, 1], point_m: [0.1475, 0, 0]}
  - {name: "3", mass_kg: 5.2, direction: [0, 0, 1], point_m: [0, 0.1475, 0]}
  - {name: "4", mass_kg: 5.2, direction: [0, 0, 1], point_m: [-0.1475, 0, 0]}
  - {name: "5", mass_kg: 5.2, direction: [-1, 0, 0], point_m: [0, -0.14, 0.005]}
  - {name: "6", mass_kg: 5.2, direction: [-1, 0, 0], point_m: [0, 0, 0.185]}
  - {name: "7", mass_kg: 5.2, direction: [-1, 0, 0], point_m: [0, 0.14, 0.005]}
  - {name: "8", mass_kg: 5.2, direction: [0, -1, 0], point_m: [0.14, 0, 0.005]}
  - {name: "9", mass_kg: 5.2, direction: [0, -1, 0], point_m: [0, 0, 0.185]}
  - {name: "10", mass_kg: 5.2, direction: [0, -1, 0], point_m: [-0.14, 0, 0.005]}
  - {name: "11", mass_kg: 5.2, direction: [1, 0, 0], point_m: [0, 0.14, 0.005]}
  - {name: "12", mass_kg: 5.2, direction: [1, 0, 0], point_m: [0, 0, 0.185]}
  - {name: "13", mass_kg: 5.2, direction: [1, 0, 0], point_m: [0, -0.14, 0.005]}
  - {name: "14", mass_kg: 5.2, direction: [0, 1, 0], point_m: [-0.14, 0, 0.005]}
  - {name: "15", mass_kg: 5.2, direction: [0, 1, 0], point_m: [0, 0, 0.185]}
  - {name: "16", mass_kg: 5.2, direction: [0, 1, 0], point_m: [0.14, 0, 0.005]}
  - {name: "17", mass_kg: 25.2, direction: [0, 0, -1], point_m: [0, 0, 0]}
  - {name: "18", mass_kg: 25.2, direction: [0, 0, 1], point_m: [0, 0, 0]}
  - {name: "19", mass_kg: 25.2, direction: [-1, 0, 0], point_m: [0, 0, 0.005], weight: 0.3}
  - {name: "20", mass_kg: 25.2, direction: [1, 0, 0], point_m: [0, 0, 0.005], weight: 0.3}
  - {name: "21", mass_kg: 25.2, direction: [0.5, 0.8660254037844386, 0], point_m: [0, 0, 0.005], weight: 0.3}
  - {name: "22", mass_kg: 25.2, direction: [-0.5, -0.8660254037844386, 0], point_m: [0, 0, 0.005], weight: 0.3}
  - {name: "23", mass_kg: 25.2, direction: [0.5, -0.8660254037844386, 0], point_m: [0, 0, 0.005], weight: 0.3}
  - {name: "24", mass_kg: 25.2, direction: [-0.5, 0.8660254037844386, 0], point_m: [0, 0, 0.005], weight: 0.3}
