// Screenshot analysis for the browser tests, without npm dependencies: the PNG is decoded in
// the page itself (an Image from a data: URL drawn on a 2D canvas, then getImageData).

// Decodes a PNG in the page (Image + 2D canvas) and classifies its pixels by the class colours.
// Lit shading scales brightness (and specular adds white), so pixels are compared by
// chromaticity: rgb / max(rgb), which is invariant to scaling for the sRGB transfer curve's
// power-law part. Dark and grey pixels are not classified.
export async function analyseScreenshot(page, png, classes) {
  return page.evaluate(
    async ({ b64, classes }) => {
      const img = new Image();
      img.src = 'data:image/png;base64,' + b64;
      await img.decode();
      const w = img.naturalWidth;
      const h = img.naturalHeight;
      const c = document.createElement('canvas');
      c.width = w;
      c.height = h;
      const g = c.getContext('2d', { willReadFrequently: true });
      g.drawImage(img, 0, 0);
      const d = g.getImageData(0, 0, w, h).data;
            // Background: the most frequent colour (16 levels per channel; the mean of that bucket).
      // Not a corner pixel: the element's screenshot has a rounded border and overlays there.
      const hist = new Map();
      for (let o = 0; o < d.length; o += 4) {
        const key = ((d[o] >> 4) << 8) | ((d[o + 1] >> 4) << 4) | (d[o + 2] >> 4);
        const e = hist.get(key) ?? [0, 0, 0, 0];
        e[0]++;
        e[1] += d[o];
        e[2] += d[o + 1];
        e[3] += d[o + 2];
        hist.set(key, e);
      }
      let top = null;
      for (const e of hist.values()) if (!top || e[0] > top[0]) top = e;
      const bg = [top[1] / top[0], top[2] / top[0], top[3] / top[0]].map(Math.round);
      const bgFraction = top[0] / (w * h);
      const norm = ([r, g, b]) => {
        const m = Math.max(r, g, b) || 1;
        return [r / m, g / m, b / m];
      };
      const targets = classes.map((cl) => ({ id: cl.id, name: cl.name, kind: cl.kind, v: norm(cl.colour) }));
      const counts = Object.fromEntries(classes.map((cl) => [cl.name, 0]));
      let differ = 0;
      let coloured = 0;
      let unmatched = 0;
      const total = w * h;
      for (let o = 0; o < d.length; o += 4) {
        const r = d[o], gg = d[o + 1], b = d[o + 2];
        if (Math.abs(r - bg[0]) + Math.abs(gg - bg[1]) + Math.abs(b - bg[2]) > 30) differ++;
        const max = Math.max(r, gg, b);
        const min = Math.min(r, gg, b);
        if (max < 40 || (max - min) / max < 0.2) continue; // too dark or grey
        coloured++;
        const v = [r / max, gg / max, b / max];
        let bestT = null;
        let bestD = Infinity;
        for (const t of targets) {
          const dd = Math.hypot(v[0] - t.v[0], v[1] - t.v[1], v[2] - t.v[2]);
          if (dd < bestD) {
            bestD = dd;
            bestT = t;
          }
        }
        if (bestT && bestD < 0.2) counts[bestT.name]++;
        else unmatched++;
      }
      return { w, h, total, bg, bgFraction, differ, coloured, unmatched, counts };
    },
    { b64: png.toString('base64'), classes },
  );
}
