//! Everything that says things: espeak-ng synthesis, audio output, recordings.
