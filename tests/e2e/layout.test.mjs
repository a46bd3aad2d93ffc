// Issue 17 items 4 and 10, checked automatically: at 1024x768 and 1280x800 the run
// (camera, preview, Start/STOP, progress, result) fits the screen without scrolling;
// no visible button is under 44 x 44 px, STOP is at least 120 x 60; the keyboard reaches
// Start first after STOP and shows a 3 px focus ring; axe-core finds no serious or
// critical violation (WCAG 2.1 A/AA), and disabled buttons keep AA contrast too.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import path from 'node:path';
import { createRequire } from 'node:module';
import { startBridge, launchBrowser, watchErrors, OUT_DIR } from './lib.mjs';

const AXE = createRequire(import.meta.url).resolve('axe-core/axe.min.js');
const SIZES = [[1024, 768], [1280, 800]];
/** What the operator needs in view for the run. */
const RUN_PARTS = ['#live-canvas', '#preview-canvas', '#btn-start', '#btn-stop', '#run-status', '.progress', '#result'];

/** Elements of `selectors` not entirely inside the viewport at scroll 0. */
async function outsideViewport(page, selectors) {
  return page.evaluate((selectors) => {
    window.scrollTo(0, 0);
    const out = [];
    for (const sel of selectors) {
      const el = document.querySelector(sel);
      if (!el) { out.push(`${sel} missing`); continue; }
      const r = el.getBoundingClientRect();
      if (r.top < 0 || r.left < 0 || r.bottom > innerHeight + 0.5 || r.right > innerWidth + 0.5 || r.width === 0) {
        out.push(`${sel} at ${Math.round(r.left)},${Math.round(r.top)}..${Math.round(r.right)},${Math.round(r.bottom)}`);
      }
    }
    if (document.documentElement.scrollWidth > innerWidth) out.push(`page scrolls sideways (${document.documentElement.scrollWidth} px)`);
    return out;
  }, selectors);
}

/** Visible buttons (and folds' summaries, and form controls) smaller than 44 x 44 px. */
async function smallTargets(page) {
  return page.evaluate(() => {
    const small = [];
    const visible = (el) => {
      const s = getComputedStyle(el);
      const r = el.getBoundingClientRect();
      return s.visibility !== 'hidden' && s.display !== 'none' && r.width > 0 && r.height > 0;
    };
    for (const el of document.querySelectorAll('button, summary, select, input[type=number]')) {
      if (!visible(el)) continue;
      const r = el.getBoundingClientRect();
      if (r.height < 44 || (el.tagName !== 'INPUT' && el.tagName !== 'SELECT' && r.width < 44)) {
        small.push(`${el.id || el.tagName.toLowerCase()} "${(el.textContent || '').trim().slice(0, 20)}" ${Math.round(r.width)}x${Math.round(r.height)}`);
      }
    }
    // Radios and checkboxes: their label is the target.
    for (const el of document.querySelectorAll('input[type=radio], input[type=checkbox]')) {
      const target = el.closest('label') ?? el;
      if (!visible(target)) continue;
      const r = target.getBoundingClientRect();
      if (r.height < 44) small.push(`${el.id} label ${Math.round(r.width)}x${Math.round(r.height)}`);
    }
    return small;
  });
}

/** Disabled buttons whose text contrast is below 4.5:1 (axe skips disabled controls). */
async function lowContrastDisabled(page) {
  return page.evaluate(() => {
    const lum = (c) => {
      const [r, g, b] = c.match(/[\d.]+/g).slice(0, 3).map(Number).map((v) => {
        v /= 255;
        return v <= 0.03928 ? v / 12.92 : ((v + 0.055) / 1.055) ** 2.4;
      });
      return 0.2126 * r + 0.7152 * g + 0.0722 * b;
    };
    const bad = [];
    for (const el of document.querySelectorAll('button:disabled')) {
      const s = getComputedStyle(el);
      if (s.display === 'none' || el.hidden) continue;
      const [a, b] = [lum(s.color), lum(s.backgroundColor)].sort((x, y) => y - x);
      const ratio = (a + 0.05) / (b + 0.05);
      if (ratio < 4.5 || Number(s.opacity) < 1) bad.push(`${el.id} ${ratio.toFixed(2)}:1 opacity ${s.opacity}`);
    }
    return bad;
  });
}

/** Serious and critical axe-core violations on the page (WCAG 2.1 A and AA). */
async function axeViolations(page) {
  await page.addScriptTag({ path: AXE });
  const result = await page.evaluate(async () => {
    // eslint-disable-next-line no-undef
    const r = await axe.run(document, { runOnly: { type: 'tag', values: ['wcag2a', 'wcag2aa', 'wcag21a', 'wcag21aa'] } });
    return r.violations.map((v) => ({ id: v.id, impact: v.impact, nodes: v.nodes.map((n) => n.target.join(' ')).slice(0, 5) }));
  });
  return result.filter((v) => v.impact === 'serious' || v.impact === 'critical');
}

test('the run fits 1024x768 and 1280x800, touch targets are 44 px, STOP 120 x 60', { timeout: 180000 }, async () => {
  const bridge = await startBridge(['--camera-fps', '5']);
  const browser = await launchBrowser();
  try {
    for (const [width, height] of SIZES) {
      const page = await browser.newPage({ viewport: { width, height } });
      const errors = watchErrors(page);
      await page.goto(`${bridge.url}#token=${bridge.token}`);
      await page.locator('#btn-start:enabled').waitFor({ timeout: 30000 });
      assert.deepEqual(await outsideViewport(page, RUN_PARTS), [], `${width}x${height}: the run is not all in view`);
      assert.deepEqual(await smallTargets(page), [], `${width}x${height}: targets under 44 px`);
      const stop = await page.locator('#btn-stop').boundingBox();
      assert.ok(stop.width >= 120 && stop.height >= 60, `STOP is ${stop.width}x${stop.height}`);
      assert.deepEqual(await lowContrastDisabled(page), [], `${width}x${height}: disabled buttons below AA`);
      // Running: Pause appears, the set-up locks; everything still fits and is big enough.
      await page.click('#btn-start');
      await page.locator('#btn-pause:visible').waitFor({ timeout: 30000 });
      assert.deepEqual(await outsideViewport(page, [...RUN_PARTS, '#btn-pause']), [], `${width}x${height} running: not all in view`);
      assert.deepEqual(await smallTargets(page), [], `${width}x${height} running: targets under 44 px`);
      assert.deepEqual(await lowContrastDisabled(page), [], `${width}x${height} running: disabled buttons below AA`);
      await page.screenshot({ path: path.join(OUT_DIR, `layout-running-${width}x${height}.png`) });
      await page.click('#btn-stop');
      await page.locator('#run-status', { hasText: 'Stopped by the operator' }).waitFor({ timeout: 10000 });
      assert.deepEqual(errors, []);
      await page.close();
    }
  } finally {
    await browser.close();
    await bridge.stop();
  }
});

test('keyboard: Start right after STOP, a 3 px focus ring; axe finds nothing serious', { timeout: 120000 }, async () => {
  const bridge = await startBridge(['--camera-fps', '5']);
  const browser = await launchBrowser();
  try {
    // The bridge's CSP forbids inline scripts; bypassed only to inject axe-core.
    const page = await browser.newPage({ viewport: { width: 1280, height: 800 }, bypassCSP: true });
    // What the page goes through (connection, STOP, Start, focus), so a failure says why.
    await page.addInitScript(() => {
      window.tcpcalTrace = [];
      let last = '';
      setInterval(() => {
        const stop = document.getElementById('btn-stop');
        const start = document.getElementById('btn-start');
        if (!stop || !start) return;
        const now = [document.getElementById('status')?.textContent, stop.disabled ? 'STOP off' : 'STOP on',
          start.disabled ? 'Start off' : 'Start on', document.activeElement?.id || document.activeElement?.tagName,
          document.getElementById('run-status')?.textContent].join(' | ');
        if (now !== last) { window.tcpcalTrace.push(`${Math.round(performance.now())} ms: ${now}`); last = now; }
      }, 10);
    });
    await page.goto(`${bridge.url}#token=${bridge.token}`);
    await page.locator('#btn-start:enabled').waitFor({ timeout: 30000 });
    // Tab from the top of the page, as after a click on its header: where keyboard navigation
    // starts is otherwise wherever the page last put or took the focus while it loaded.
    await page.mouse.click(2, 2);
    const order = [];
    for (let i = 0; i < 6 && order.at(-1) !== 'btn-start'; i++) {
      await page.keyboard.press('Tab');
      order.push(await page.evaluate(() => document.activeElement.id || document.activeElement.tagName));
    }
    const state = await page.evaluate(() => ({
      stop: document.getElementById('btn-stop').disabled ? 'STOP disabled' : 'STOP enabled',
      status: document.getElementById('run-status').textContent,
      banner: document.getElementById('banner').hidden ? '' : document.getElementById('banner').textContent,
    }));
    if (order[0] !== 'btn-stop') {
      const trace = await page.evaluate(() => window.tcpcalTrace.join('\n'));
      assert.fail(`first tab stop: ${order} (${JSON.stringify(state)})\npage trace:\n${trace}\nbridge log:\n${bridge.log().slice(-4000)}`);
    }
    assert.ok(order.includes('btn-start') && order.length <= 4, `Start is reached within 4 tabs: ${order}`);
    const ring = await page.evaluate(() => {
      const s = getComputedStyle(document.activeElement);
      return { width: parseFloat(s.outlineWidth), style: s.outlineStyle };
    });
    assert.ok(ring.width >= 3 && ring.style !== 'none', `focus ring ${JSON.stringify(ring)}`);
    await page.screenshot({ path: path.join(OUT_DIR, 'focus-start.png') });
    assert.deepEqual(await axeViolations(page), [], 'operator page, idle');

    // The observer's page (everything disabled, the banner shown).
    const obs = await browser.newPage({ viewport: { width: 1024, height: 768 }, bypassCSP: true });
    await obs.goto(bridge.url);
    await obs.locator('#banner:visible').waitFor({ timeout: 20000 });
    assert.deepEqual(await axeViolations(obs), [], 'observer page');
    assert.deepEqual(await lowContrastDisabled(obs), [], 'observer page: disabled buttons below AA');
  } finally {
    await browser.close();
    await bridge.stop();
  }
});

test('when the run is done the result is on the screen at 1024x768 (demo twin)', { timeout: 360000 }, async () => {
  const bridge = await startBridge();
  const browser = await launchBrowser();
  try {
    const page = await browser.newPage({ viewport: { width: 1024, height: 768 } });
    const errors = watchErrors(page);
    // A small camera (640 x 480) keeps the in-page twin quick on a shared machine.
    await page.goto(`${bridge.url}?demo&cell=cone45_vga`);
    await page.locator('#btn-start:enabled').waitFor({ timeout: 30000 });
    await page.fill('#speed', '100');
    await page.click('#btn-start');
    await page.locator('#tool-data', { hasText: /^\$TOOL_DATA\[1\]=\{X / }).waitFor({ timeout: 300000 });
    await page.waitForTimeout(1000);
    const parts = [...RUN_PARTS.filter((p) => p !== '#result'), '#result-table', '#tool-data', '#btn-copy', '#btn-download'];
    const out = await page.evaluate((selectors) => selectors.flatMap((sel) => {
      const el = document.querySelector(sel);
      if (!el) return [`${sel} missing`];
      const r = el.getBoundingClientRect();
      return r.top < 0 || r.bottom > innerHeight || r.right > innerWidth ? [`${sel} at ${Math.round(r.top)}..${Math.round(r.bottom)}`] : [];
    }), parts);
    assert.deepEqual(out, [], 'the finished run with its result is not all on the screen');
    assert.deepEqual(await smallTargets(page), [], 'targets under 44 px with the result shown');
    // The tool number goes into the line, Copy says so, the download is named.
    await page.fill('#tool-number', '4');
    await page.locator('#tool-data', { hasText: /^\$TOOL_DATA\[4\]=\{X / }).waitFor({ timeout: 5000 });
    assert.match(await page.locator('#r-a').textContent(), /deg$/);
    const [download] = await Promise.all([page.waitForEvent('download'), page.click('#btn-download')]);
    assert.match(download.suggestedFilename(), /^tcpcal-session_\d{4}-\d\d-\d\d_\d{4}_tool4\.json$/);
    await page.screenshot({ path: path.join(OUT_DIR, 'layout-result-1024x768.png') });
    assert.deepEqual(errors, []);
  } finally {
    await browser.close();
    await bridge.stop();
  }
});
