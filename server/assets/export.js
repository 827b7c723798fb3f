// Export: the selected responder's track, or every responder's in one file, as GeoJSON or
// CSV, downloaded from the track API. Owns what was downloaded last (the tests read it).

import { $ } from './dom.js';
import { api, enc } from './api.js';
import { sorted } from './responders.js';
import { selectedName } from './shown.js';

let lastExport = null;

/** The last download: { name, bytes }, or null. */
export const lastDownload = () => lastExport;

function download(name, text, type) {
  const url = URL.createObjectURL(new Blob([text], { type }));
  const a = document.createElement('a');
  a.href = url; a.download = name;
  document.body.append(a); a.click(); a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
  lastExport = { name, bytes: text.length };
}

const trackText = async (name, fmt) => (await api(`/api/v1/responders/${enc(name)}/track?format=${fmt}`)).text();

async function exportOne(fmt) {
  const selected = selectedName();
  if (!selected) return;
  const text = await trackText(selected, fmt);
  download(`${selected}.${fmt}`, text, fmt === 'csv' ? 'text/csv' : 'application/geo+json');
}

async function exportAll(fmt) {
  const names = sorted().map((r) => r.name).sort();
  if (fmt === 'geojson') {
    const features = [];
    for (const n of names) {
      try {
        const g = JSON.parse(await trackText(n, 'geojson'));
        for (const f of g.features || []) { f.properties = Object.assign({ responder: n }, f.properties); features.push(f); }
      } catch (e) { console.warn(n, e.message); }
    }
    download('strider-tracks.geojson', JSON.stringify({ type: 'FeatureCollection', features }), 'application/geo+json');
  } else {
    let out = '';
    for (const n of names) {
      try {
        const lines = (await trackText(n, 'csv')).split('\n').filter((l) => l);
        if (!out && lines.length) out = `responder,${lines[0]}\n`;
        for (const l of lines.slice(1)) out += `${n},${l}\n`;
      } catch (e) { console.warn(n, e.message); }
    }
    download('strider-tracks.csv', out, 'text/csv');
  }
}

/** The header's and the detail's export buttons. */
export function wireExports() {
  $('export-geojson').onclick = () => exportAll('geojson');
  $('export-csv').onclick = () => exportAll('csv');
  $('x-geojson').onclick = () => exportOne('geojson');
  $('x-csv').onclick = () => exportOne('csv');
}
