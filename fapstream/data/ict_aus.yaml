# ICT-FaceKit expression shapes -> fapstream action units (FACS ids of fapstream/face/aus.py).
#
# Read by fapstream.importers.ict. `shapes` lists every expression OBJ of ICT Face Model Light
# (FaceXModel/, 53 ARKit-style shapes + PupilDilate_L/R + cheekRaiser_L/R). A shape with `au` becomes
# the rig target of that name (the shape itself, weight 1); a shape with `au: null` is kept under its
# own ICT name, so a "rig bank" can still use every shape. `kind` says what a shape moves: face (skin,
# lips, jaw), gaze (eyelids following an eye rotation) or pupil.
#
# Sides: ICT's "_L" is the face's own left (+x), like fapstream's. Checked on the geometry, not
# trusted from the names: every *_L shape moves vertices at +x 5-900x more than at -x (and *_R the
# mirror); jawLeft moves the chin toward +x (mean dx of the moved vertices +0.58 cm), so it is AU30_L.
# tests/test_ict.py re-checks all of this on the files.
#
# `combinations` are action units ICT has no single shape for: target = sum of weight x shape.
# Their component shapes are also kept under their ICT names.
version: 1

shapes:
  browInnerUp_L:    {au: AU1_L, kind: face}   # inner brow raiser (ICT README: AU1)
  browInnerUp_R:    {au: AU1_R, kind: face}
  browOuterUp_L:    {au: AU2_L, kind: face}   # outer brow raiser (AU2)
  browOuterUp_R:    {au: AU2_R, kind: face}
  browDown_L:       {au: AU4_L, kind: face}   # brow lowerer (AU4)
  browDown_R:       {au: AU4_R, kind: face}
  eyeWide_L:        {au: AU5_L, kind: face}   # upper lid raiser (AU5)
  eyeWide_R:        {au: AU5_R, kind: face}
  cheekSquint_L:    {au: AU6_L, kind: face}   # cheek raiser (README: AU6 = cheekSquint)
  cheekSquint_R:    {au: AU6_R, kind: face}
  eyeSquint_L:      {au: AU7_L, kind: face}   # lid tightener (AU7)
  eyeSquint_R:      {au: AU7_R, kind: face}
  noseSneer_L:      {au: AU9_L, kind: face}   # nose wrinkler (AU9)
  noseSneer_R:      {au: AU9_R, kind: face}
  # one-sided upper-lip raise: AU10 in fapstream (sided there); the ICT README files it under AU11
  # (nasolabial deepener) and gives AU10 to mouthShrugUpper, a midline-only upper-lip lift
  mouthUpperUp_L:   {au: AU10_L, kind: face}
  mouthUpperUp_R:   {au: AU10_R, kind: face}
  mouthSmile_L:     {au: AU12_L, kind: face}  # lip corner puller (AU12)
  mouthSmile_R:     {au: AU12_R, kind: face}
  mouthDimple_L:    {au: AU14_L, kind: face}  # dimpler (AU14)
  mouthDimple_R:    {au: AU14_R, kind: face}
  mouthFrown_L:     {au: AU15_L, kind: face}  # lip corner depressor (AU15)
  mouthFrown_R:     {au: AU15_R, kind: face}
  mouthLowerDown_L: {au: AU16_L, kind: face}  # lower lip depressor (AU16)
  mouthLowerDown_R: {au: AU16_R, kind: face}
  mouthShrugLower:  {au: AU17, kind: face}    # chin raiser: pushes the lower lip and chin up (AU17)
  mouthPucker:      {au: AU18, kind: face}    # lip pucker (AU18)
  mouthStretch_L:   {au: AU20_L, kind: face}  # lip stretcher: corner pulled out, +1.3 cm mouth width both sides (AU20)
  mouthStretch_R:   {au: AU20_R, kind: face}
  mouthFunnel:      {au: AU22, kind: face}    # lip funneler (AU22)
  jawOpen:          {au: AU26, kind: face}    # jaw drop: 3.3 cm lip gap at full strength (README files it as AU27)
  jawForward:       {au: AU29, kind: face}    # jaw thrust (AU29)
  jawLeft:          {au: AU30_L, kind: face}  # jaw sideways toward the face's left (+x): checked on the chin
  jawRight:         {au: AU30_R, kind: face}
  cheekPuff_L:      {au: AU34_L, kind: face}  # cheek puff (fapstream AU34; README: AU33 cheek blow)
  cheekPuff_R:      {au: AU34_R, kind: face}
  eyeBlink_L:       {au: AU43_L, kind: face}  # eyes closed (fapstream AU43; README: AU45 blink, the same shape)
  eyeBlink_R:       {au: AU43_R, kind: face}

  # kept under their ICT names
  cheekRaiser_L:    {au: null, kind: face}    # ICT's second cheek raiser, close to cheekSquint (same peak vertex); AU6 uses cheekSquint
  cheekRaiser_R:    {au: null, kind: face}
  mouthPress_L:     {au: null, kind: face}    # one-sided lip press: component of AU24 and AU23 (unsided there)
  mouthPress_R:     {au: null, kind: face}
  mouthRollLower:   {au: null, kind: face}    # lower lip rolled in: component of AU28 and AU23
  mouthRollUpper:   {au: null, kind: face}    # upper lip rolled in: component of AU28 and AU23
  mouthShrugUpper:  {au: null, kind: face}    # midline upper-lip lift (0.6 cm): component of AU25
  mouthClose:       {au: null, kind: face}    # closes the lips relative to an open jaw: meaningful only with jawOpen (alone the lips cross by 3.9 cm)
  mouthLeft:        {au: null, kind: face}    # whole mouth shifted toward +x (no FACS unit)
  mouthRight:       {au: null, kind: face}    # whole mouth shifted toward -x
  eyeLookUp_L:      {au: null, kind: gaze}    # eyelids and skin following a gaze up; the eyeball itself does not move
  eyeLookUp_R:      {au: null, kind: gaze}
  eyeLookDown_L:    {au: null, kind: gaze}
  eyeLookDown_R:    {au: null, kind: gaze}
  eyeLookIn_L:      {au: null, kind: gaze}
  eyeLookIn_R:      {au: null, kind: gaze}
  eyeLookOut_L:     {au: null, kind: gaze}
  eyeLookOut_R:     {au: null, kind: gaze}
  PupilDilate_L:    {au: null, kind: pupil}   # widens the pupil hole of the iris (0.45 cm at the rim)
  PupilDilate_R:    {au: null, kind: pupil}

combinations:
  # lip tightener: lips narrowed (-0.2 cm width), red parts thinner, pressed, not protruded
  AU23: {mouthPress_L: 0.5, mouthPress_R: 0.5, mouthRollLower: 0.35, mouthRollUpper: 0.35, mouthPucker: 0.35}
  # lip pressor: the two one-sided presses (README: AU24 = mouthPress_L + mouthPress_R)
  AU24: {mouthPress_L: 1.0, mouthPress_R: 1.0}
  # lips part without a jaw drop: lower lip down both sides + the midline upper-lip lift (about 0.95 cm gap)
  AU25: {mouthLowerDown_L: 1.0, mouthLowerDown_R: 1.0, mouthShrugUpper: 0.5}
  # mouth stretch: the jaw fully dropped, the lips pulled apart (AU25's shapes) and half stretched:
  # a 4.2 cm lip gap where AU26 alone gives 3.3
  AU27: {jawOpen: 1.0, mouthLowerDown_L: 1.0, mouthLowerDown_R: 1.0, mouthShrugUpper: 0.5, mouthStretch_L: 0.5, mouthStretch_R: 0.5}
  # lip suck: both lips rolled in (README: AU28 = mouthRollLower + mouthRollUpper)
  AU28: {mouthRollLower: 1.0, mouthRollUpper: 1.0}
