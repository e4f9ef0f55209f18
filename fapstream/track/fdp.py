"""MediaPipe FaceMesh landmarks as MPEG-4 feature points: the authored map, and the landmarks that move only with
the skull.

``LANDMARK_OF_FP`` names, for each FDP feature point the low-level FAPs move (and those the FAPU are measured
on), the landmark of MediaPipe's canonical face mesh at the same place (468-477: the irises, which
``refine_landmarks`` adds). Landmark numbers follow the model's own side convention: the picture's left first, so
the subject's right eye is 33 (outer corner) to 133 (inner); the MPEG-4 left (+x, the subject's left) is the
picture's right. The choices, group by group:

- jaw and chin: 2.1 the chin's bottom front 175, 2.10 the chin boss 199;
- inner lips (the contact line): middles 13/14, corners 308/78, the upper lip's half-way points 311/81 and the
  lower lip's 402/178;
- outer lips (vermilion border): middles 0/17, corners 291/61, upper half-way 269/39, lower 405/181, the peaks
  of Cupid's bow 267/37 (8.10/8.9);
- eyes: the upper lid's middle 386/159 and the lower lid's 374/145, the iris centres 473/468 (3.5/3.6), outer
  corners 263/33, inner corners 362/133, the outer lids' centres below 450/230 and above 257/27;
- brows: inner ends 336/107, tops 334/105, tails 300/70 (the brow's upper contour, which the model follows);
- cheeks: 5.1/5.2 the cheek's centre beside the mouth 436/216, 5.3/5.4 the cheekbone 347/118;
- nose: the nostrils' outer borders 327/98 (9.1/9.2), the bottom edges 326/97 (9.5/9.4), tip 4 (9.3), the nose
  bone's lower edge 197 (9.12) and its sides 419/196, bottom middle (subnasale) 2 (9.15).

``RIGID`` lists the landmarks a head pose is fitted to. FaceMesh's model moves nearly all of its landmarks with the
face (the forehead's up to 0.13 inter-ocular distances when the brows rise, the face outline's 0.05 with the jaw);
least the band from the eye corners under the eyes to the nose's sides (at most 0.03 over the sample streams
rendered on both built-in faces without head motion; the lid contour, the subnasale and the philtrum left out,
which blinks and the upper lip move). That band alone is narrow in depth, so the set adds the forehead, the face
outline above the jaw and the nose's ridge: their spread steadies the rotation more than their motion disturbs
it (head angle RMS error over the samples, both faces: 1.0-2.9 degrees with the band alone, 0.4-2.0 with it).
``BAND`` is the band alone: how far it is from moving rigidly is the fit's confidence.
The map is used by :mod:`.analysis` (video to FAP) and by the FaceMesh cross-check of an avatar's FPs
(:mod:`fapstream.bank.fplandmarks`).
"""

from __future__ import annotations

LANDMARK_OF_FP = {
    "2.1": 175, "2.2": 13, "2.3": 14, "2.4": 308, "2.5": 78, "2.6": 311, "2.7": 81, "2.8": 402, "2.9": 178,
    "2.10": 199,
    "3.1": 386, "3.2": 159, "3.3": 374, "3.4": 145, "3.5": 473, "3.6": 468, "3.7": 263, "3.8": 133, "3.9": 450,
    "3.10": 230, "3.11": 362, "3.12": 33, "3.13": 257, "3.14": 27,
    "4.1": 336, "4.2": 107, "4.3": 334, "4.4": 105, "4.5": 300, "4.6": 70,
    "5.1": 436, "5.2": 216, "5.3": 347, "5.4": 118,
    "8.1": 0, "8.2": 17, "8.3": 291, "8.4": 61, "8.5": 269, "8.6": 39, "8.7": 405, "8.8": 181, "8.9": 37,
    "8.10": 267,
    "9.1": 327, "9.2": 98, "9.3": 4, "9.4": 97, "9.5": 326, "9.12": 197, "9.13": 419, "9.14": 196, "9.15": 2,
}

# forehead (high, above the brows' reach), temples and the outline down to the ears, nose bridge, eye corners
BAND = (33, 133, 362, 263,  # eye corners
        20, 22, 23, 24, 25, 26, 110, 112, 230, 231, 232, 233, 243,  # under the right eye (the picture's left)
        250, 252, 253, 255, 256, 341, 451, 452, 453, 463,  # under the left
        114, 120, 121, 128, 141, 174, 188, 242,  # the nose's right side
        343, 349, 350, 357, 370, 399, 437, 462)  # its left side
RIGID = BAND + (6, 197, 195, 168, 1, 4, 5,  # the nose's ridge
                10, 338, 297, 332, 284, 109, 67, 103, 54, 151, 9, 8,  # the forehead
                251, 389, 356, 454, 323, 21, 162, 127, 234, 93)  # the outline above the jaw
EYES = {"L": (473, 263, 362), "R": (468, 33, 133)}  # MPEG-4 side: (iris centre, outer corner, inner corner)
