# tiny test rig (tests/data/tinyrig/make_tinyrig.py writes this file): FDP id -> vertex index.
# Ids are quoted: YAML would read 2.10 as the number 2.1.
neutral: neutral
name: tinyrig
units: cm
fp:
  "2.1": 8
  "2.2": 110
  "2.3": 76
  "2.4": 95
  "2.5": 91
  "3.1": 233
  "3.2": 225
  "3.3": 199
  "3.4": 191
  "3.5": 216
  "3.6": 208
  "3.7": 217
  "3.8": 210
  "3.11": 214
  "3.12": 207
  "4.1": 247
  "4.2": 245
  "4.3": 250
  "4.4": 242
  "4.5": 252
  "4.6": 240
  "8.1": 127
  "8.2": 59
  "8.3": 96
  "8.4": 90
  "9.3": 161
  "9.15": 144
  "11.1": 263
parts:
  lips: [[56, 62], [73, 79], [90, 96], [107, 113], [124, 130]]
  sclera: [[289, 300]]
eyes:
  L: [[289, 294]]
  R: {vertices: [[295, 300]], centre: [-3.3, 3.6, 6.6107]}
pivot: [0.0, -2.0, 0.0]
skin: [[0, 288]]
