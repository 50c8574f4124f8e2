"""Speech: text to synthesised audio with phoneme timing (espeak-ng), phonemes
to visemes with coarticulation, and the FAP track that animates a face."""
