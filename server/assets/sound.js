// The alarm sound's voice: a Web Audio context (started on the first gesture, as browsers
// require), square-wave beeps, and the header's on/off button. Owns the context, the
// switch and the count of beeps asked for (sounded or not).

import { $ } from './dom.js';

let on = true;
let audio = null;
let beeps = 0;

/** Beeps asked for so far, sounded or not. */
export const beepCount = () => beeps;

/** The audio context exists and runs (call from a user gesture). */
export function ensureAudio() {
  if (!audio) {
    const AC = window.AudioContext || window.webkitAudioContext;
    if (AC) audio = new AC();
  }
  if (audio && audio.state === 'suspended') audio.resume();
}

/** A beep of `freq` Hz for `dur` s, when the sound is on. */
export function beep(freq, dur) {
  beeps++;
  if (!on || !audio) return;
  const a = audio, o = a.createOscillator(), g = a.createGain();
  o.type = 'square'; o.frequency.value = freq;
  g.gain.setValueAtTime(0.0001, a.currentTime);
  g.gain.exponentialRampToValueAtTime(0.25, a.currentTime + 0.01);
  g.gain.exponentialRampToValueAtTime(0.0001, a.currentTime + dur);
  o.connect(g).connect(a.destination);
  o.start(); o.stop(a.currentTime + dur + 0.02);
}

/** The header's sound on/off button. */
export function wireSound() {
  $('sound').onclick = () => { on = !on; $('sound').textContent = on ? 'Sound on' : 'Sound off'; ensureAudio(); };
}
