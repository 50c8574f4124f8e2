"""Units, standard sizes, tolerances and tuned constants, in one place.

Lengths are millimetres unless a name says otherwise. Axes follow the ICT
model: +x is the subject's left, +y up, +z out of the face.
"""

from __future__ import annotations

# --- units ---------------------------------------------------------------
#: The ICT archive is in centimetres; the studio works in millimetres.
MM_PER_CM = 10.0

# --- MPEG-4 (ISO/IEC 14496-2) ---------------------------------------------
#: Feature-point groups 2-11 and their sizes: 84 points in all.
FDP_GROUP_SIZES = {2: 14, 3: 14, 4: 6, 5: 4, 6: 4, 7: 1, 8: 10, 9: 15, 10: 10, 11: 6}
#: Number of feature points of groups 2-11.
N_FDP = sum(FDP_GROUP_SIZES.values())
#: FAPU distances are split into 1024 units; the angular unit AU is 1e-5 rad.
FAPU_DIVISOR = 1024.0
AU_RADIANS = 1e-5

# --- facial database -------------------------------------------------------
#: Default size, seed and per-mode truncation (in SD) of the facial database
#: drawn from the ICT identity space.
DATABASE_SIZE = 500
DATABASE_SEED = 20261214
DATABASE_SIGMA = 3.0
#: Percentiles reported for every measure.
SUMMARY_PERCENTILES = (1, 5, 25, 50, 75, 95, 99)

# --- statistical FDP model -------------------------------------------------
#: Fraction of the FDP variance the PCA model keeps (components chosen by it).
PCA_EXPLAINED_VARIANCE = 0.98

# --- calibration -----------------------------------------------------------
#: Stage (a), the statistical fit: the FDP residual is modelled as Gaussian
#: noise of this SD (mm) against the N(0, 1) prior on each ICT identity
#: weight; the ridge weight is its square. Feature points on rigid parts do
#: not enter stage (a): the ICT modes scale eyes and teeth, the studio keeps
#: them rigid, so those points do not follow the linear model.
CALIBRATION_NOISE_MM = 0.1
#: Relative weight of low-quality feature points in stage (a).
LOW_QUALITY_WEIGHT = 0.5
#: Alternations of rigid alignment and identity fit in stage (a) when the
#: FDP set's pose is unknown (``pose="rigid"``).
CALIBRATION_ITERATIONS = 4
#: Stage (b), the Hardy-multiquadric RBF with a linear term (scipy's
#: ``multiquadric`` kernel sqrt(1 + (eps r)^2), eps = 1 / shape). First a
#: stiff, smooth pass over all control points (large shape, small
#: smoothing), then a soft, local pass that is exact at its points.
RBF_STIFF_SHAPE_MM = 120.0
RBF_STIFF_SMOOTHING = 1e-3
RBF_SOFT_SHAPE_MM = 15.0
#: What "met" means: the largest FDP error a calibration may leave (mm).
CALIBRATION_FDP_TOLERANCE_MM = 0.1
#: Rigid parts must keep edge lengths to this relative tolerance.
RIGID_EDGE_TOLERANCE = 1e-3
#: Unfolding of flipped triangles: the smoothing radii (mm) tried in turn
#: around each fold (see studio/calibration/untangle.py).
UNTANGLE_RADII_MM = (0.75, 1.5, 3.0, 6.0)
#: Where even that leaves folds and a fold-free version of the face exists (a
#: caricature's source), the mesh blends back to it around each fold: a
#: Gaussian of this radius (mm), halfway per round, at most this many rounds.
RELAX_SIGMA_MM = 4.0
RELAX_ITERATIONS = 30
#: Skin over the rigid parts (studio/calibration/clearance.py). The generic
#: eyeballs and teeth, put back rigidly, can be larger than the eyes and mouth
#: the identity fit shaped the lids, cheeks and lips for (a third smaller at
#: caricature factor 2), so skin may end up inside them and they show through.
#: Skin within BAND (mm) of a part on the generic face and facing away from it
#: is checked: normals' cosine above FACING, the outer skin over the part,
#: not the lids' and lips' inner sides, which lie on the eyeballs and teeth
#: unseen, nor the rims of the lids and lips (at 0.3 the lips' seam of
#: database face 42 counted, where the teeth show through the parted lips).
CLEARANCE_BAND_MM = 25.0
CLEARANCE_FACING = 0.5
#: Skin is over (or under) a part where it lies within OFFSET (mm) of the
#: normal at its nearest part vertex; farther to the side (past the gums'
#: edge, under the jaw) its height over the part means nothing. The band is
#: wide because a caricature's skin slides far over the parts (a cheek 17 mm
#: from the gums on the generic face lies on them at factor 2).
CLEARANCE_OFFSET_MM = 3.0
#: Each checked vertex must keep a height over the part of at least
#: min(h0 - CONTACT, FLOOR), h0 its height on the generic face: skin over a
#: part keeps FLOOR (mm) of tissue (at 0 the part shows through, in flecks
#: between the vertices); skin lying on it (the lid margins and eye corners,
#: h0 < CONTACT + FLOOR) may press in by up to CONTACT below its rest height,
#: as the ICT identities themselves do by up to 1.7 mm. None of the 100
#: database and 100 random faces the tests use breaks this (the closest keeps
#: 0.09 mm more); caricatures at factor 2 do, by up to 10 mm.
CLEARANCE_CONTACT_MM = 2.0
CLEARANCE_FLOOR_MM = 0.15
#: A vertex below its floor is pushed up to min(h0, CLEARANCE_MM); once the
#: correction moves a vertex, it is pushed until within DONE (mm) of that.
CLEARANCE_MM = 0.5
CLEARANCE_DONE_MM = 0.05
#: A vertex's height over a part changes by at most how far it moved relative
#: to the part; skin that stays more than SCREEN (mm) above its goal by that
#: bound is not looked up (the margin covers the discrete surface's error).
CLEARANCE_SCREEN_MM = 0.5
#: The pushes are spread over the skin around as a smooth field: Gaussians of
#: radius max(SIGMA, SPREAD x the push) (mm), so the field's slope stays
#: below 0.61 / SPREAD whatever the push (steeper fields fold the already
#: squeezed triangles of a caricature); at most ITERATIONS rounds.
CLEARANCE_SIGMA_MM = 4.0
CLEARANCE_SPREAD = 1.5
CLEARANCE_ITERATIONS = 12
#: Where the fold fallback blends a caricature back towards its source, the
#: skin is pushed out of the parts again and the blend repeated on any new
#: folds, at most this many times (of the 100 benchmark faces at factor 2, 90
#: need one blend, one two and two three; the limit leaves one spare).
CLEARANCE_RELAX_ROUNDS = 4

# --- muscles ---------------------------------------------------------------
#: The ridge on muscle activations is charged per (peak displacement / this)^2,
#: so it penalises how far a muscle moves the skin, not the arbitrary scale of
#: its contraction; rescaling a muscle's pull leaves every fit unchanged. The
#: value is the pull the tuned muscles had when the ridge weights were chosen.
RIDGE_REFERENCE_MM = 45.0
#: Contraction 1 is this much beyond the strongest scanned action unit: the
#: strongest ICT action-unit preset uses 1 / 1.4 of each muscle's range.
MUSCLE_HEADROOM = 1.4

# --- animation -------------------------------------------------------------
#: Skin relaxation: weight of the muscles' own displacement against the
#: springs (a vertex has about six springs of weight 1).
SKIN_DATA_WEIGHT = 8.0
#: Skin farther than this from every muscle and jaw/eyelid zone is treated
#: as bone (fixed) when it lies on the scalp, neck or nasal bones (mm).
BONE_MARGIN_MM = 15.0
#: Neighbour-averaging sweeps of the normals along which muscles pull.
NORMAL_SMOOTHING_SWEEPS = 30
#: Low-level FAP values beyond these are clamped (with a warning): four
#: times the face's reference distance for FAPU-valued FAPs, half a turn for
#: angles (AU = 1e-5 rad).
FAP_LIMIT_UNITS = 4096.0
FAP_LIMIT_AU = 314159.0

# --- identikit ---------------------------------------------------------------
#: A slider request counts as met within this fraction of its population range.
IDENTIKIT_SLIDER_TOLERANCE = 0.005
#: Standardised PCA scores are bounded to ±this in the identikit solve (a face
#: beyond it is no longer plausible, whatever it was asked to be).
IDENTIKIT_Z_LIMIT = 4.0
#: The identikit never returns a face farther than this from the mean face
#: (Mahalanobis distance in the FDP model; the database's largest is about 8.1,
#: its 99th percentile 7.3): beyond, requests are reported unmet instead.
#: Faces at 11 still looked human (checked by eye; at 17 the teeth came
#: through the cheeks), but extreme slider mixes near 11 left folded
#: triangles after calibration more often and slowed it; at 9 some
#: in-range slider mixes could no longer be met (one needed 9.6): 10 keeps
#: the identikit just beyond the real population.
IDENTIKIT_MAX_MAHALANOBIS = 10.0
#: Stopping tolerance of the constrained solve on the objective |z|^2 / 2: a
#: change of 1e-6 is far below what a face shows, and stricter values only
#: make shape requests run into the iteration limit.
IDENTIKIT_FTOL = 1e-6
#: Iteration limit of one constrained (SLSQP) solve.
IDENTIKIT_MAX_ITERATIONS = 60
#: Finite-difference step of the constraint Jacobians, in z units.
IDENTIKIT_FD_STEP = 1e-4
#: Weight of the squared (range-scaled) misses in the softened solve, against
#: 1/2 |z|^2: a miss of 1 % of a range costs as much as about 1.4 SD.
IDENTIKIT_SOFT_WEIGHT = 1e4


# --- single-photo fit (studio/photo/fit.py) ----------------------------------
#: Alternations of camera, contour and shape solves.
PHOTO_FIT_ITERATIONS = 8
#: Ridge weight on the ICT identity weights (their prior is N(0, 1)), in units
#: of one landmark's noise: 1 means one SD of a mode costs as much as one
#: landmark off by its noise.
PHOTO_IDENTITY_PRIOR = 1.0
#: The fit keeps each identity weight within ±this many SD (the database's
#: and the random generator's range): a photo never makes an implausible head.
PHOTO_IDENTITY_LIMIT = 3.0
#: L2 weight on expression weights (0..1) in the same units: expressions are
#: rarer than identity variation and trade against it. Priors (1, 4), noise
#: 1.5 % and the ±4 SD bound were chosen on a small grid over the synthetic
#: test and the four annotated photos (1 % noise fits the photos closer but
#: with identity weights far outside the population).
PHOTO_EXPRESSION_PRIOR = 4.0
#: Landmark noise assumed by the fit, as a share of the outer-eye-corner distance.
PHOTO_LANDMARK_NOISE = 0.02
#: Trust in the sliding contour landmarks relative to the others: where an
#: annotator or a detector puts the outline varies most, and at full weight
#: they pushed identities to the population's edge (photos' identity norm
#: 10-14 at 1, 6-10 at 0.3, with the same reprojection error).
PHOTO_CONTOUR_WEIGHT = 0.3
#: How far below the chin (mm of the generic face) the contour band reaches:
#: under the jaw, whose lower edge is the outline of a turned or raised head.
PHOTO_CONTOUR_BELOW_CHIN_MM = 35.0
#: Angle between the rays along which the face's outline is sought (degrees).
PHOTO_CONTOUR_RAY_DEG = 1.0
#: The band's normals (which side faces the camera) are recomputed every this
#: many fit iterations (every 1, 2 or 4 gave the same benchmark errors).
PHOTO_CONTOUR_NORMALS_EVERY = 4
#: A photo's landmarks must show at least this many points to be fitted (a
#: profile shows about half of the 68; the camera needs a few off-plane ones).
PHOTO_MIN_VISIBLE = 12
#: Photos larger than this many megapixels are refused before decoding (a
#: guard against decompression bombs; a 50 MP camera photo is fine).
PHOTO_MAX_MEGAPIXELS = 50.0
#: The photo encoder's 2D eigen-space keeps this share of the database's
#: landmark-shape variance.
PHOTO_ENCODER_VARIANCE = 0.98
#: Ridge weight of the encoder's regressors (on unit-variance codes, 500 faces).
PHOTO_ENCODER_RIDGE = 1.0
#: Training views per database face: one frontal and neutral, the others turned
#: (yaw ±30°, pitch ±15°) with mild random expressions, so the estimate holds
#: for photos that are not frontal.
PHOTO_ENCODER_VIEWS = 4
#: Seed of those views (the encoder is the same on every run).
PHOTO_ENCODER_SEED = 20261215
#: Photo texture (studio/photo/texture.py): width and height of the skin tile, texels.
PHOTO_TEXTURE_SIZE = 1024
#: A surface point takes the photo's colour fully when its normal is within
#: acos(FULL) of the view direction, not at all below acos(MIN) (grazing
#: angles smear the photo).
PHOTO_TEXTURE_FACING_MIN = 0.25
PHOTO_TEXTURE_FACING_FULL = 0.6
#: A point is hidden when the depth buffer has something this much nearer (mm).
PHOTO_TEXTURE_DEPTH_TOLERANCE_MM = 5.0
#: The forehead (from this many nose lengths above the brows' top) takes the
#: photo only where it looks like the cheeks' skin: within this luminance
#: ratio and this hue difference (sum over r, g, b of the chromaticity
#: differences); twice as far, not at all (a fringe of hair, a hat).
PHOTO_TEXTURE_FOREHEAD_START = 0.05
PHOTO_TEXTURE_SKIN_LUMINANCE_RATIO = 1.5
PHOTO_TEXTURE_SKIN_HUE = 0.15

# --- caricature (studio/generators/caricature.py) -----------------------------
#: Exaggeration factors the caricature accepts: 0 is the mean face (the
#: extreme anti-caricature), 1 the face itself; beyond 4 faces leave anything
#: human and the calibration folds.
CARICATURE_MAX_FACTOR = 4.0
#: Gauss-Newton iterations of the proportions caricature.
CARICATURE_ITERATIONS = 8
#: Finite-difference step for the proportions' Jacobian (mm).
CARICATURE_STEP_MM = 0.01
#: Weight of the change against the proportions' targets: missing a target by
#: one population SD costs as much as moving this many SD along a mode.
CARICATURE_SD_PER_MODE = 10.0
#: How firmly the proportions not being exaggerated keep their values,
#: relative to the ones being changed.
CARICATURE_OTHERS_WEIGHT = 0.3

# --- expression transfer (studio/animation/expression_transfer.py) -----------
#: The FAPU ratios known at the feature points spread over the skin with
#: Gaussian weights of this SD (mm): about the spacing of the points, so a
#: vertex takes the scale of the features around it.
TRANSFER_SPREAD_MM = 12.0
#: Weight, against one feature point at distance 0, of the face's overall
#: scale (geometric mean of its ES, ENS, MNS and MW ratios): far from every
#: feature point (neck, scalp) displacements take that scale.
TRANSFER_GLOBAL_WEIGHT = 0.05
#: Largest weight of one expression in a mix: beyond the scanned extreme
#: (weight 1) the ICT shapes extrapolate into implausible faces.
EXPRESSION_MAX_WEIGHT = 1.0
#: Jaw opening (rad) of the ``tongueOut`` blendshape: the tongue cannot pass
#: closed teeth, and ARKit captures show the jaw dropping as it comes out.
TONGUE_JAW_OPEN = 0.12
#: How far (mm) the ``tongueOut`` tongue tip reaches in front of the lips.
TONGUE_OUT_PAST_LIPS_MM = 10.0
#: The tongue's thrust fades from full to nothing over this height (mm),
#: centred on the lower lip, so the floor of the mouth stays behind the chin.
TONGUE_OUT_FADE_MM = 8.0

# --- speech (studio/speech/) -------------------------------------------------
#: Speaking rates espeak-ng accepts (words per minute; its default is 175).
SPEECH_MIN_RATE_WPM = 80
SPEECH_MAX_RATE_WPM = 450
#: Coarticulation (Cohen & Massaro dominance): a segment's dominance decays
#: exponentially with a time constant of REACH x its length, at least
#: MIN_SCALE (s): neighbours overlap, short sounds still reach their shape.
COARTICULATION_REACH = 0.35
COARTICULATION_MIN_SCALE_S = 0.025
#: Blinks while speaking: intervals drawn uniformly in this range (s), each
#: blink closing over CLOSE_S and opening over OPEN_S (a real blink's ~100
#: and ~150 ms); the upper lids take this share of the closure (IRISD: the
#: top and bottom FAPs summing to 1024 close the eye).
SPEECH_BLINK_INTERVAL_S = (2.0, 6.0)
SPEECH_BLINK_CLOSE_S = 0.1
SPEECH_BLINK_OPEN_S = 0.15
SPEECH_BLINK_UPPER_SHARE = 0.8
#: Slight head motion: smooth noise of this SD per axis (pitch, yaw, roll, in
#: degrees), with components slower than this period (s).
SPEECH_HEAD_SD_DEG = (1.2, 1.5, 0.6)
SPEECH_HEAD_PERIOD_S = 1.5
#: Longest text one clip takes (characters, about 1 minute of speech per
#: 1,000): beyond it a clip is better made in parts.
SPEECH_MAX_CHARS = 100_000
#: Coarticulation is computed over blocks of this many frames, each with the
#: segments whose dominance reaches it: a dominance beyond REACH_SCALES time
#: scales of its centre (below exp(-50) of its peak) is left out.
COARTICULATION_BLOCK_FRAMES = 512
COARTICULATION_REACH_SCALES = 50.0

# --- bounded least squares (studio/animation/bounded.py) --------------------
#: Active-set rounds of the warm-started solver before it hands a frame's
#: problem to scipy's BVLS, and its optimality tolerance (relative to the
#: size of the gradient's terms).
BOUNDED_MAX_ROUNDS = 12
BOUNDED_KKT_TOLERANCE = 1e-12

# --- crowds (studio/crowd/) -----------------------------------------------
#: Faces per shard (one Dask task; its manifest part is written when all are done).
CROWD_SHARD_SIZE = 100
#: Candidates planned per step, and candidates tried per face asked for
#: before the limits are called too tight.
CROWD_PLAN_BATCH = 2048
CROWD_MAX_TRIES_PER_FACE = 50
#: Squared Mahalanobis distances this close to the limit are recomputed by
#: direct differences, so no decision depends on how BLAS sums.
CROWD_DISTANCE_EDGE = 1e-6
